"""perception.geometry: checks, back-projection, transforms, projection, ARC loading."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from perception.errors import PerceptionInputError
from perception.geometry import (
    arc_bin_bounds,
    backproject,
    intrinsics_matrix,
    invert_pose,
    load_arc_bin_position,
    load_arc_scene,
    load_arc_view,
    project,
    transform_points,
    validate_depth,
    validate_K,
    validate_pose,
    validate_view,
)
from perception.types import CameraView
from perception_scenes import ARC_DATA

K = intrinsics_matrix(600.0, 610.0, 320.0, 240.0)


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def test_perception_input_error_is_value_error():
    assert issubclass(PerceptionInputError, ValueError)


def test_intrinsics_matrix_layout():
    np.testing.assert_array_equal(K, [[600, 0, 320], [0, 610, 240], [0, 0, 1]])


@pytest.mark.parametrize(
    "bad, fragment",
    [
        (np.eye(4), "3x3"),
        (np.array([[600, 0, 320], [0, 610, 240], [0, 0, 2.0]]), "last row"),
        (np.array([[600, 0, 0], [0, 610, 0], [320, 240, 1.0]]), "last row"),  # transposed
        (np.array([[-600, 0, 320], [0, 610, 240], [0, 0, 1.0]]), "focal"),
        (np.array([[np.nan, 0, 320], [0, 610, 240], [0, 0, 1.0]]), "finite"),
        (np.array([["a", "b", "c"]] * 3), "numeric"),
    ],
)
def test_validate_K_rejects(bad, fragment):
    with pytest.raises(PerceptionInputError, match=fragment):
        validate_K(bad)


def test_validate_pose_accepts_rigid_and_rejects_the_rest():
    T = pose(rot_z(0.3), (1, 2, 3))
    np.testing.assert_array_equal(validate_pose(T), T)
    scaled = T.copy()
    scaled[:3, :3] *= 1.01
    with pytest.raises(PerceptionInputError, match="orthonormal"):
        validate_pose(scaled)
    mirrored = T.copy()
    mirrored[:3, 0] *= -1
    with pytest.raises(PerceptionInputError, match="det"):
        validate_pose(mirrored)
    bottom = T.copy()
    bottom[3, 0] = 0.1
    with pytest.raises(PerceptionInputError, match="last row"):
        validate_pose(bottom)
    with pytest.raises(PerceptionInputError, match="4x4"):
        validate_pose(np.eye(3))
    nan = T.copy()
    nan[0, 3] = np.nan
    with pytest.raises(PerceptionInputError, match="finite"):
        validate_pose(nan)


def test_validate_depth_converts_and_rejects():
    d64 = np.full((4, 5), 0.5)
    out = validate_depth(d64)
    assert out.dtype == np.float32 and out.shape == (4, 5)
    d32 = np.zeros((4, 5), np.float32)
    assert validate_depth(d32) is d32  # no copy when already right
    for bad, fragment in [
        (np.full((4, 5), np.nan, np.float32), "finite"),
        (np.full((4, 5), np.inf, np.float32), "finite"),
        (np.full((4, 5), -0.1, np.float32), "non-negative"),
        (np.full((4, 5), 5000, np.uint16), "floating"),  # raw 0.1 mm units
        (np.full((4, 5), 900.0, np.float32), "units"),  # millimetres passed as metres
        (np.zeros((4, 5, 1), np.float32), r"\(H, W\)"),
    ]:
        with pytest.raises(PerceptionInputError, match=fragment):
            validate_depth(bad)


def test_validate_view_checks_every_field():
    good = CameraView(np.zeros((4, 5, 3), np.uint8), np.zeros((4, 5), np.float32), K, np.eye(4))
    assert validate_view(good) is good
    with pytest.raises(PerceptionInputError, match="color"):
        validate_view(CameraView(np.zeros((4, 6, 3), np.uint8), good.depth, K, np.eye(4)))
    with pytest.raises(PerceptionInputError, match="uint8"):
        validate_view(CameraView(np.zeros((4, 5, 3), np.float32), good.depth, K, np.eye(4)))
    with pytest.raises(PerceptionInputError, match="cam_to_world"):
        validate_view(CameraView(good.color, good.depth, K, np.eye(4) * 2))
    with pytest.raises(PerceptionInputError, match="CameraView"):
        validate_view("not a view")


def test_flat_plane_backprojects_to_its_depth():
    depth = np.full((48, 64), 1.25, np.float32)
    depth[10, 20] = 0.0  # one missing reading
    Ks = intrinsics_matrix(50.0, 55.0, 31.5, 23.5)
    pts = backproject(depth, Ks)
    assert pts.shape == (48, 64, 3) and pts.dtype == np.float32
    assert np.isnan(pts[10, 20]).all()
    ok = depth > 0
    np.testing.assert_allclose(pts[..., 2][ok], 1.25)
    v, u = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(pts[..., 0][ok], ((u - 31.5) * 1.25 / 50.0)[ok], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(pts[..., 1][ok], ((v - 23.5) * 1.25 / 55.0)[ok], rtol=1e-6, atol=1e-7)


def test_project_inverts_backproject_including_skew():
    Ks = np.array([[50.0, 0.7, 31.5], [0, 55.0, 23.5], [0, 0, 1]])
    depth = np.random.default_rng(0).uniform(0.3, 2.0, (48, 64)).astype(np.float32)
    u, v = project(backproject(depth, Ks), Ks)
    vv, uu = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(u, uu, atol=1e-3)
    np.testing.assert_allclose(v, vv, atol=1e-3)


def test_project_gives_nan_behind_camera():
    u, v = project(np.array([[0.1, 0.2, -1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]]), K)
    assert np.isnan(u[:2]).all() and np.isnan(v[:2]).all()
    assert (u[2], v[2]) == (320.0, 240.0)


def test_transform_points_rotation_translation_and_inverse():
    T = pose(rot_z(np.pi / 2), (1.0, 2.0, 3.0))
    p = transform_points(np.array([1.0, 0.0, 0.0]), T)
    np.testing.assert_allclose(p, [1.0, 3.0, 3.0], atol=1e-12)
    cloud = np.random.default_rng(1).normal(size=(5, 7, 3)).astype(np.float32)
    out = transform_points(cloud, T)
    assert out.shape == cloud.shape and out.dtype == np.float32
    np.testing.assert_allclose(transform_points(out, invert_pose(T)), cloud, atol=1e-5)
    with pytest.raises(PerceptionInputError, match=r"\(\.\.\., 3\)"):
        transform_points(np.zeros((5, 2)), T)
    with pytest.raises(PerceptionInputError):
        transform_points(cloud, T * 2)


def test_load_arc_view_reads_the_real_format():
    folder = ARC_DATA / "two-view-bin"
    if not folder.is_dir():
        pytest.skip(f"ARC data not found at {folder}")
    view = load_arc_view(folder, "input-0")
    assert view.color.shape == (480, 640, 3) and view.color.dtype == np.uint8
    assert view.depth.shape == (480, 640) and view.depth.dtype == np.float32
    bgr = cv2.imread(str(folder / "input-0.color.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(view.color, bgr[..., ::-1])  # RGB, not OpenCV's BGR
    raw = cv2.imread(str(folder / "input-0.depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(view.depth, raw / 10000.0, rtol=1e-6)
    np.testing.assert_allclose(view.K, np.loadtxt(folder / "camera-0.intrinsics.txt"))
    np.testing.assert_allclose(view.cam_to_world, np.loadtxt(folder / "camera-0.pose.txt"))
    other = load_arc_view(folder, "background-1")
    np.testing.assert_allclose(other.cam_to_world, np.loadtxt(folder / "camera-1.pose.txt"))
    single = load_arc_view(ARC_DATA / "single-view", "test-image")
    np.testing.assert_array_equal(single.cam_to_world, np.eye(4))  # no pose given: camera frame
    np.testing.assert_allclose(single.K, np.loadtxt(ARC_DATA / "single-view" / "test-camera-intrinsics.txt"))


def test_arc_bin_bounds_match_the_original_grid():
    b = arc_bin_bounds(np.array([0.9745, 0.1828, -0.22]))
    assert b.x == pytest.approx((0.6745, 1.2745))
    assert b.y == pytest.approx((-0.0172, 0.3828))
    assert b.z == pytest.approx((-0.22, 0.08))
    folder = ARC_DATA / "two-view-bin"
    if folder.is_dir():
        np.testing.assert_allclose(load_arc_bin_position(folder), [0.9745, 0.1828, -0.22])


def _copy_two_view(tmp_path, skip=()):
    """A copy of the ARC two-view folder without the files in `skip` (or skip the test)."""
    import shutil

    folder = ARC_DATA / "two-view-bin"
    if not folder.is_dir():
        pytest.skip(f"ARC data not found at {folder}")
    out = tmp_path / "scene"
    out.mkdir()
    for f in folder.iterdir():
        if f.name not in skip:
            shutil.copy(f, out / f.name)
    return out


def test_load_arc_scene_reads_everything(tmp_path):
    views, backgrounds, bounds = load_arc_scene(_copy_two_view(tmp_path))
    assert len(views) == len(backgrounds) == 2
    assert bounds == arc_bin_bounds(load_arc_bin_position(ARC_DATA / "two-view-bin"))


def test_missing_files_in_a_dataset_folder_are_named(tmp_path):
    folder = _copy_two_view(tmp_path, skip=("camera-1.pose.txt", "input-0.depth.png", "bin-position.txt"))
    with pytest.raises(FileNotFoundError) as err:
        load_arc_scene(folder)
    for name in ("camera-1.pose.txt", "input-0.depth.png", "bin-position.txt"):
        assert name in str(err.value)
    # One view at a time: a calibrated camera without its pose is an error, not the identity.
    with pytest.raises(FileNotFoundError, match="camera-1.pose.txt"):
        load_arc_view(folder, "background-1")
    with pytest.raises(FileNotFoundError, match="input-0.depth.png"):
        load_arc_view(folder, "input-0")
    with pytest.raises(FileNotFoundError, match="bin-position.txt"):
        load_arc_bin_position(folder)
    with pytest.raises(FileNotFoundError, match="not a directory"):
        load_arc_scene(tmp_path / "nowhere")


def test_malformed_dataset_files_are_named(tmp_path):
    folder = _copy_two_view(tmp_path)
    (folder / "camera-0.pose.txt").write_text("1 0 0\n0 1 0\n")
    with pytest.raises(PerceptionInputError, match="camera-0.pose.txt"):
        load_arc_view(folder, "input-0")
    (folder / "camera-0.pose.txt").write_text("2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n")  # scaled: not rigid
    with pytest.raises(PerceptionInputError, match="cam_to_world.*camera-0.pose.txt"):
        load_arc_view(folder, "input-0")
    (folder / "bin-position.txt").write_text("one two three\n")
    with pytest.raises(PerceptionInputError, match="bin-position.txt"):
        load_arc_bin_position(folder)
    cv2.imwrite(str(folder / "input-1.depth.png"), np.zeros((480, 640), np.uint8))  # 8-bit depth
    with pytest.raises(PerceptionInputError, match="input-1.depth.png"):
        load_arc_view(folder, "input-1")
