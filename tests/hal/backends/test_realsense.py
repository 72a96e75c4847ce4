"""The RealSense backend on `rs.software_device` (skipped when pyrealsense2 is not installed)."""
from __future__ import annotations

import numpy as np
import pytest

from hal import registry
from hal.errors import DeviceFault, DeviceTimeout
from hal.interfaces import LifecycleState
from hal.registry import BackendContext
from hal.safety import SafetyEnvelope

W, H = 64, 48


def test_the_backend_is_registered_without_importing_pyrealsense2():
    cls = registry.lookup("camera", "realsense")
    cam = cls.from_config("rs", {"serial": "123", "pose": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.5, 0, 0, 0, 1]},
                          BackendContext(locations={}, safety=SafetyEnvelope()))
    assert cam.serial == "123"


try:
    import pyrealsense2 as rs
except ImportError as exc:  # the optional extra
    rs = None
    _why = f"pyrealsense2 not installed ({exc})"

needs_rs = pytest.mark.skipif(rs is None, reason=_why if rs is None else "")


class SoftwareSource:
    """A software RealSense: a depth and a colour sensor feeding an rs.syncer."""

    def __init__(self, depth_units: float = 1e-4, color_format=None) -> None:
        self.dev = rs.software_device()
        self.ds, self.cs = self.dev.add_sensor("Depth"), self.dev.add_sensor("Color")
        self.dp = self.ds.add_video_stream(self._stream(rs.stream.depth, 2, rs.format.z16, 0))
        self.cp = self.cs.add_video_stream(self._stream(rs.stream.color, 3, color_format or rs.format.rgb8, 1))
        self.ds.add_read_only_option(rs.option.depth_units, depth_units)
        ext = rs.extrinsics()
        ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
        self.dp.register_extrinsics_to(self.cp, ext)
        self.sync = rs.syncer()
        self.n = 0

    @staticmethod
    def _stream(kind, bpp, fmt, uid):
        i = rs.intrinsics()
        i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = W, H, 50.0, 51.0, 31.5, 23.5
        i.model, i.coeffs = rs.distortion.none, [0.0] * 5
        s = rs.video_stream()
        s.type, s.width, s.height, s.fps, s.bpp, s.fmt, s.intrinsics, s.index, s.uid = kind, W, H, 30, bpp, fmt, i, 0, uid
        return s

    def push(self, depth: np.ndarray, color: np.ndarray) -> None:
        for sensor, profile, pixels, bpp in ((self.ds, self.dp, depth, 2), (self.cs, self.cp, color, 3)):
            f = rs.software_video_frame()
            f.pixels, f.stride, f.bpp = pixels, W * bpp, bpp
            f.timestamp, f.domain, f.frame_number = self.n * 33.0, rs.timestamp_domain.hardware_clock, self.n
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
        self.n += 1

    # FrameSource
    def start(self):
        self.ds.open(self.dp)
        self.cs.open(self.cp)
        self.ds.start(self.sync)
        self.cs.start(self.sync)

    def wait(self, timeout_ms):
        return self.sync.wait_for_frames(timeout_ms)

    def stop(self):
        for s in (self.ds, self.cs):
            s.stop()
            s.close()

    @property
    def depth_scale(self):
        return self.ds.get_option(rs.option.depth_units)

    @property
    def color_intrinsics(self):
        return self.cp.as_video_stream_profile().get_intrinsics()

    @property
    def serial(self):
        return "software-0"


@needs_rs
@pytest.mark.parametrize("align", [True, False])
def test_frames_from_a_software_device(align):
    from hal.backends.realsense import RealSenseCamera

    src = SoftwareSource()
    pose = np.eye(4)
    pose[:3, 3] = (0.1, 0.2, 0.9)
    cam = RealSenseCamera("rs", pose=pose.ravel().tolist(), timeout=0.5, align=align, source=src)
    cam.configure()
    cam.activate()
    depth = np.full((H, W), 7500, np.uint16)
    depth[10, 20] = 0
    color = np.zeros((H, W, 3), np.uint8)
    color[..., 0] = 200
    for _ in range(3):
        src.push(depth, color)
    f = cam.capture()
    assert f.depth.dtype == np.float32 and f.depth.shape == (H, W)
    assert float(f.depth[24, 32]) == pytest.approx(0.75, abs=1e-4)
    assert float(f.depth[10, 20]) == 0.0 or align  # alignment may fill a single hole
    assert f.color.shape == (H, W, 3) and tuple(f.color[0, 0]) == (200, 0, 0)
    i = f.intrinsics
    assert (i.width, i.height, i.fx, i.fy, i.cx, i.cy) == (W, H, 50.0, 51.0, 31.5, 23.5)
    np.testing.assert_allclose(f.cam_to_world, pose)
    assert f.serial == "software-0" == cam.serial
    cam.close()


@needs_rs
def test_bgr_colour_is_converted():
    from hal.backends.realsense import RealSenseCamera

    src = SoftwareSource(color_format=rs.format.bgr8)
    cam = RealSenseCamera("rs", timeout=0.5, align=False, source=src)
    cam.configure()
    cam.activate()
    color = np.zeros((H, W, 3), np.uint8)
    color[..., 0] = 200  # blue in BGR
    for _ in range(3):
        src.push(np.zeros((H, W), np.uint16), color)
    assert tuple(cam.capture().color[0, 0]) == (0, 0, 200)
    cam.close()


@needs_rs
def test_no_frames_is_a_timeout_and_a_fault():
    from hal.backends.realsense import RealSenseCamera

    cam = RealSenseCamera("rs", timeout=0.1, source=SoftwareSource())
    cam.configure()
    cam.activate()
    with pytest.raises(DeviceTimeout, match="rs: capture: RealSense"):
        cam.capture()
    assert cam.state is LifecycleState.FAULT
    cam.close()


@needs_rs
def test_a_bad_pose_is_refused():
    from hal.backends.realsense import RealSenseCamera

    with pytest.raises(DeviceFault, match="pose must be 4x4"):
        RealSenseCamera("rs", pose=[1, 2, 3], source=SoftwareSource()).configure()
