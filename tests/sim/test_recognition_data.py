"""The recognition data set: held items at the station, the catalog, no novel item in training;
and the Table 3 benchmark on it."""
import hashlib
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from perception.recognition_eval import load_samples, markdown, table3
from sim.arc_items import NOVEL_ITEMS, default_items_folder, read_items
from sim.datagen.recognition import RecognitionConfig, generate
from sim.product_pool import generated_label, pool_product

ITEMS = default_items_folder()
SUBSET = ("crayons", "glue_sticks", "flashlight", "speed_stick")  # 2 known, 2 novel


@pytest.fixture(scope="module")
def item_subset(tmp_path_factory):
    if not ITEMS.is_dir():
        pytest.skip(f"ARC items not found at {ITEMS}")
    folder = tmp_path_factory.mktemp("items")
    for name in SUBSET:
        shutil.copytree(ITEMS / name, folder / name, copy_function=shutil.copyfile)
        for root, dirs, files in os.walk(folder / name):
            for entry in dirs + files:
                os.chmod(os.path.join(root, entry), 0o755)
    return read_items(folder)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, item_subset):
    out = tmp_path_factory.mktemp("recognition")
    generate(out, ["train", "test"], RecognitionConfig(samples_per_item=2, pool_items=3, seed=5), items=item_subset)
    return out


def test_layout_splits_and_no_novel_item_in_training(dataset):
    meta = json.loads((dataset / "dataset.json").read_text())
    assert meta["format"] == "pickfirst.recognition/1"
    assert meta["splits"] == {"train": 2 * (2 + 3), "test": 2 * 4}
    train = json.loads((dataset / "train" / "samples.json").read_text())
    test = json.loads((dataset / "test" / "samples.json").read_text())
    assert not {s["item"] for s in train} & set(NOVEL_ITEMS)
    assert {s["item"] for s in train} == {"crayons", "glue_sticks", "pool-0000", "pool-0001", "pool-0002"}
    assert {s["item"] for s in test} == set(SUBSET)
    catalog = {e["name"]: e for e in json.loads((dataset / "products" / "catalog.json").read_text())}
    assert catalog["flashlight"]["known"] is False and catalog["crayons"]["known"] is True
    assert catalog["crayons"]["images"] == 6  # the real photo and five studio renders
    cams = json.loads((dataset / "cameras.json").read_text())
    assert [c["name"] for c in cams] == ["recognition-0", "recognition-1", "recognition-2", "recognition-3"]
    for s in test:
        for cam in s["views"]:
            assert (dataset / "test" / s["id"] / f"{cam}.color.png").is_file()
            assert (dataset / "test" / s["id"] / f"{cam}.depth.png").is_file()


def test_every_view_sees_the_held_item_below_the_tool(dataset):
    for sample in load_samples(dataset, "test"):
        seen = 0
        for view in sample.views:
            depth = view.depth
            assert depth.dtype == np.float32 and (depth > 0).any()
            seen += int(((depth > 0) & (depth < 0.42 - 0.003)).sum() > 30)
        assert seen >= 2, sample.id  # the object hangs in front of most cameras


def test_same_seed_same_files(tmp_path, item_subset, dataset):
    generate(tmp_path, ["test"], RecognitionConfig(samples_per_item=2, pool_items=3, seed=5), items=item_subset)

    def digest(root):
        return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
                for p in sorted((root / "test").rglob("*.png"))}
    assert digest(tmp_path) == digest(dataset)


def test_table3_scores_every_sample_against_the_catalog(dataset):
    table = table3(dataset, "test")
    assert table["samples"] == 8 and table["candidates"] == 4
    for row in table["rows"].values():
        assert row["counts"]["known"][1] == 4 and row["counts"]["novel"][1] == 4
        assert 0.0 <= row["mixed"] <= 100.0
    assert table["rows"]["colour histogram + weight"]["mixed"] >= table["rows"]["colour histogram"]["mixed"]
    text = markdown(table)
    assert text.startswith("| Method | K vs N | Known | Novel | Mixed |") and "colour histogram + weight" in text


def test_cli_eval_recognition_names_a_missing_data_set(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "eval", "recognition", "--data", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "dataset.json" in proc.stderr and "cannot read" in proc.stderr


def test_pool_products_are_many_distinct_and_repeatable(tmp_path):
    labels = {hashlib.sha1(generated_label(np.random.default_rng([4242, i])).tobytes()).hexdigest()
              for i in range(200)}
    assert len(labels) == 200
    a = pool_product(7, root=tmp_path)
    assert pool_product(7, root=tmp_path) == a and a.name == "pool-0007" and os.path.exists(a.urdf)
