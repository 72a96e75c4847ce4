"""Product catalogs from a folder in the ARC 2017 item layout."""
import json

import cv2
import numpy as np
import pytest

from hal.backends.folder_catalog import FolderCatalog
from hal.errors import DeviceFault


def item(root, name, weight=0.2, known=True, images=2, meta=None):
    folder = root / name
    folder.mkdir(parents=True)
    (folder / f"{name}.json").write_text(json.dumps(meta if meta is not None else
                                                    {"name": name, "weight": weight, "known": known}))
    for i in range(images):
        im = np.zeros((20, 30, 3), np.uint8)
        im[:, :, 2] = 200  # red in BGR
        cv2.imwrite(str(folder / f"{name}_Top_{i:02d}.png"), im)


def started(path):
    cat = FolderCatalog("catalog", path)
    cat.configure()
    cat.activate()
    return cat


def test_items_with_weights_split_and_rgb_images(tmp_path):
    item(tmp_path, "Avery_Binder", 0.317)
    item(tmp_path, "Mesh_Cup", 0.1, known=False, images=1)
    items = started(tmp_path).items()
    assert [(i.name, i.mass, i.known, len(i.images)) for i in items] == [
        ("Avery_Binder", 0.317, True, 2), ("Mesh_Cup", 0.1, False, 1)]
    assert items[0].images[0].shape == (20, 30, 3)
    assert tuple(items[0].images[0][0, 0]) == (200, 0, 0)  # RGB, not OpenCV's BGR


@pytest.mark.parametrize("meta, message", [
    ({"weight": -1}, "weight: expected a positive mass in kilograms, got -1"),
    ({"weight": "heavy"}, "weight: expected a positive mass"),
    ({"weight": 0.1, "known": "yes"}, "known: expected true or false"),
])
def test_bad_item_files_are_device_faults_naming_the_file(tmp_path, meta, message):
    item(tmp_path, "Thing", meta=meta)
    with pytest.raises(DeviceFault, match=message) as info:
        started(tmp_path)
    assert "Thing.json" in str(info.value)


def test_missing_folder_images_or_json(tmp_path):
    with pytest.raises(DeviceFault, match="does not exist"):
        started(tmp_path / "nope")
    with pytest.raises(DeviceFault, match="no item sub-folders"):
        started(tmp_path)
    item(tmp_path, "NoImages", images=0)
    with pytest.raises(DeviceFault, match="no product images"):
        started(tmp_path)
    (tmp_path / "NoImages" / "NoImages.json").unlink()
    with pytest.raises(DeviceFault, match="expected one .json file"):
        started(tmp_path)
