"""Segmenting the held object in an upward-looking camera by depth."""
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.held import crop, held_object_mask
from perception.types import CameraView

K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])
UP = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 0], [0, 0, 0, 1]])  # camera at origin looking up +z


def view(depth):
    return CameraView(np.zeros(depth.shape + (3,), np.uint8), depth.astype(np.float32), K, UP)


def test_pixels_nearer_than_the_tool_are_the_object():
    depth = np.zeros((120, 160), np.float32)
    depth[:, :] = 0.0  # sky: nothing
    depth[40:80, 60:100] = 0.35  # the object hangs 5 cm below the tool
    depth[10:20, 10:20] = 0.45  # the tool itself, above the tool centre point
    tcp = UP[:3, :3] @ np.array([0.0, 0.0, 0.40])  # 0.4 m in front of the camera
    mask = held_object_mask(view(depth), tcp)
    assert mask[40:80, 60:100].all()
    assert mask.sum() == 40 * 40


def test_tool_behind_the_camera_is_an_input_error():
    with pytest.raises(PerceptionInputError, match="behind the camera"):
        held_object_mask(view(np.ones((120, 160))), np.array([0.0, 0.0, 0.4]))  # world +z is behind it


def test_crop_cuts_the_padded_box_and_refuses_empty_masks():
    image = np.arange(120 * 160 * 3, dtype=np.uint8).reshape(120, 160, 3)
    mask = np.zeros((120, 160), bool)
    mask[50:60, 70:75] = True
    img, m = crop(image, mask, pad=2)
    assert img.shape == (14, 9, 3) and m.sum() == 50
    assert np.array_equal(img, image[48:62, 68:77])
    with pytest.raises(PerceptionInputError, match="empty"):
        crop(image, np.zeros_like(mask))
