"""The replay camera serves the real ARC 2017 captures through the HAL (skipped if absent)."""
from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal import registry
from hal.backends.replay_camera import ReplayCamera
from hal.errors import DeviceFault, ProtocolError
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope

ARC_DATA = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "arc2017"
TWO_VIEW = ARC_DATA / "two-view-bin"
SINGLE_VIEW = ARC_DATA / "single-view"

needs_data = pytest.mark.skipif(not (TWO_VIEW / "input-0.depth.png").is_file(),
                                reason=f"ARC 2017 sample data not found at {ARC_DATA} (expected shared/ beside the repo)")


def started(cam):
    cam.configure()
    cam.activate()
    return cam


@needs_data
def test_serves_the_two_view_capture_with_its_calibration():
    cam = started(ReplayCamera("tote_cam_1", TWO_VIEW, "input-1"))
    frame = cam.capture()
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    assert frame.depth.shape == (480, 640) and frame.depth.dtype == np.float32
    raw = cv2.imread(str(TWO_VIEW / "input-1.depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(frame.depth, raw.astype(np.float32) * 1e-4, rtol=1e-6)
    bgr = cv2.imread(str(TWO_VIEW / "input-1.color.png"))
    np.testing.assert_array_equal(frame.color, bgr[..., ::-1])
    K = np.loadtxt(TWO_VIEW / "camera-1.intrinsics.txt")
    i = frame.intrinsics
    assert (i.width, i.height) == (640, 480)
    assert (i.fx, i.fy, i.cx, i.cy) == pytest.approx((K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    np.testing.assert_allclose(frame.cam_to_world, np.loadtxt(TWO_VIEW / "camera-1.pose.txt"))
    np.testing.assert_allclose(cam.pose(), frame.cam_to_world)
    assert 0.3 < float(np.median(frame.depth[frame.depth > 0])) < 1.5  # a bin seen from about a metre
    assert frame.serial == "replay-two-view-bin-input-1"
    cam.close()


@needs_data
def test_frames_through_the_hal_equal_perceptions_own_loader():
    from perception.geometry import load_arc_view

    view = load_arc_view(TWO_VIEW, "input-0")
    frame = started(ReplayCamera("c", TWO_VIEW, "input-0")).capture()
    np.testing.assert_array_equal(frame.color, view.color)
    np.testing.assert_array_equal(frame.depth, view.depth)
    np.testing.assert_allclose(frame.intrinsics.matrix(), view.K)
    np.testing.assert_allclose(frame.cam_to_world, view.cam_to_world)


@needs_data
def test_perception_runs_on_a_replayed_capture():
    from perception.suction import suction_affordance
    from perception.types import CameraView

    def view(stem):
        f = started(ReplayCamera(stem, TWO_VIEW, stem)).capture()
        return CameraView(f.color, f.depth, f.intrinsics.matrix(), f.cam_to_world)

    smap = suction_affordance(view("input-0"), view("background-0"))
    aff = np.asarray(smap.affordance)
    assert aff.shape == (480, 640) and np.nanmax(aff) > 0.5


@needs_data
def test_single_view_has_no_pose_and_one_intrinsics_file():
    cam = started(ReplayCamera("c", SINGLE_VIEW, ["test-image", "test-background"]))
    a, b = cam.capture(), cam.capture()
    np.testing.assert_array_equal(a.cam_to_world, np.eye(4))
    assert a.intrinsics.fx == pytest.approx(616.521545)
    assert not np.array_equal(a.depth, b.depth)  # the list cycles
    np.testing.assert_array_equal(cam.capture().depth, a.depth)


@needs_data
def test_from_config():
    cam = registry.lookup("camera", "replay").from_config(
        "tote_cam_0", {"folder": str(TWO_VIEW), "stem": "input-0", "serial": "SR300-0"},
        BackendContext(locations={}, safety=SafetyEnvelope()))
    started(cam)
    assert cam.serial == "SR300-0" and cam.capture().serial == "SR300-0"


def test_a_missing_folder_or_frame_is_a_device_fault(tmp_path):
    cam = ReplayCamera("c", tmp_path / "nowhere", "input-0")
    with pytest.raises(DeviceFault, match="c: configure: no folder"):
        cam.configure()
    assert cam.state is LifecycleState.FAULT
    (tmp_path / "camera-0.intrinsics.txt").write_text("600 0 320\n0 600 240\n0 0 1\n")
    with pytest.raises(DeviceFault, match="no recorded frame"):
        ReplayCamera("c", tmp_path, "input-0").configure()


def test_a_corrupt_frame_is_a_protocol_error(tmp_path):
    (tmp_path / "camera-0.intrinsics.txt").write_text("600 0 320\n0 600 240\n0 0 1\n")
    (tmp_path / "input-0.color.png").write_bytes(b"\x89PNG not really")
    (tmp_path / "input-0.depth.png").write_bytes(b"junk")
    with pytest.raises(ProtocolError, match="not a readable image"):
        ReplayCamera("c", tmp_path, "input-0").configure()


def test_a_synthetic_recording_round_trips(tmp_path):
    color = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.full((48, 64), 7500, np.uint16)
    cv2.imwrite(str(tmp_path / "input-0.color.png"), color[..., ::-1])
    cv2.imwrite(str(tmp_path / "input-0.depth.png"), depth)
    (tmp_path / "camera-0.intrinsics.txt").write_text("60 0 32\n0 61 24\n0 0 1\n")
    np.savetxt(tmp_path / "camera-0.pose.txt", np.diag([1.0, -1.0, -1.0, 1.0]))
    frame = started(ReplayCamera("c", tmp_path)).capture()
    np.testing.assert_array_equal(frame.color, color)
    assert float(frame.depth[0, 0]) == pytest.approx(0.75)
    assert (frame.intrinsics.width, frame.intrinsics.height, frame.intrinsics.fy) == (64, 48, 61.0)
    np.testing.assert_allclose(frame.cam_to_world, np.diag([1.0, -1.0, -1.0, 1.0]))


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=200), st.binary(max_size=200), st.booleans())
def test_arbitrary_file_contents_only_ever_raise_protocol_error(k_bytes, img_bytes, png_header):
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        (folder / "camera-0.intrinsics.txt").write_bytes(k_bytes)
        head = b"\x89PNG\r\n\x1a\n" if png_header else b""
        (folder / "input-0.color.png").write_bytes(head + img_bytes)
        (folder / "input-0.depth.png").write_bytes(head + img_bytes[::-1])
        try:
            ReplayCamera("c", folder).configure()
        except ProtocolError:
            pass
