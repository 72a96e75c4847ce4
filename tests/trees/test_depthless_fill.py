"""The tree's look for objects without depth: a large dropout over the floor is an object,
a thin strip of them (edge dropouts beside an object the cameras see) is not."""
from types import SimpleNamespace

import numpy as np

from perception.types import CameraView
from trees.context import PerceptionSettings
from trees.perceive import DEPTHLESS_MIN_CELLS, ProposeSuction, location_bounds


def overhead_view(holes) -> CameraView:
    """A camera 0.75 m straight above the tote's floor; depth 0 in each (row, col) slice."""
    h, w, f = 480, 640, 615.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    cam_to_world = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 0.75], [0, 0, 0, 1.0]])
    depth = np.full((h, w), 0.75, np.float32)
    for rows, cols in holes:
        depth[rows, cols] = 0.0
    return CameraView(np.full((h, w, 3), 90, np.uint8), depth, K, cam_to_world)


def test_only_dropout_blobs_of_an_object_size_are_filled():
    glass = (slice(200, 260), slice(300, 380))  # about 7 x 10 cm of floor: an object
    strip = (slice(100, 104), slice(100, 160))  # 5 mm x 7 cm: edge dropouts
    behaviour = ProposeSuction()
    behaviour.task = SimpleNamespace(perception=PerceptionSettings())
    bounds = location_bounds((0.0, 0.0, 0.0), (0.6, 0.4), 0.12)
    heightmap, unseen = behaviour._look_for_objects_without_depth([overhead_view([glass, strip])], bounds)
    assert unseen >= DEPTHLESS_MIN_CELLS
    rows, cols = np.nonzero(heightmap.filled)
    xs = bounds.x[0] + (cols + 0.5) * heightmap.resolution
    ys = bounds.y[0] + (rows + 0.5) * heightmap.resolution
    # the glass's floor spans x -2.4 to 7.3 cm; the strip's lies at x -27 to -19 cm, y 17 cm
    assert xs.min() > -0.03 and xs.max() < 0.08
    assert len(xs) > 1500  # about the glass's 7 x 10 cm of 2 mm cells
    np.testing.assert_allclose(heightmap.height[heightmap.filled], 0.03)
    assert not (heightmap.height[~heightmap.filled] > 0).any()
