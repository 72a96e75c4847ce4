"""Intel RealSense RGB-D cameras through pyrealsense2 (`backend = "realsense"`), an optional extra.

pyrealsense2 is not a dependency of pickfirst: it is imported when a RealSense camera
is configured, so the registry and the simulator never need it (install it with
``pip install pyrealsense2``; on Linux it needs libusb-1.0). Depth is aligned to the
colour stream (`rs.align`), scaled by the sensor's depth units to float32 metres, and
served with the colour stream's intrinsics and the configured camera-to-world pose.

The frames come from a `FrameSource`: a `pipeline` on a real device by default, or any
object with the same four members (tests use `rs.software_device` behind an
`rs.syncer`). RealSense errors are RuntimeError: at start they become
DeviceDisconnected, while waiting for frames DeviceTimeout.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hal.errors import DeviceDisconnected, DeviceFault, DeviceTimeout, ProtocolError
from hal.interfaces import RGBDCamera
from hal.registry import BackendContext, Option
from hal.types import Intrinsics, RGBDFrame


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # the optional extra is not installed
        raise ImportError(f"pyrealsense2 is needed for RealSense cameras: pip install pyrealsense2 ({exc})") from exc
    return rs


class FrameSource(Protocol):
    def start(self) -> None: ...

    def wait(self, timeout_ms: int) -> Any:
        """The next frameset (raises RuntimeError on timeout, as pyrealsense2 does)."""
        ...

    def stop(self) -> None: ...

    @property
    def depth_scale(self) -> float: ...

    @property
    def color_intrinsics(self) -> Any: ...

    @property
    def serial(self) -> str: ...


class PipelineSource:
    """A real camera: an rs.pipeline streaming z16 depth and rgb8 colour."""

    def __init__(self, serial: str | None, width: int, height: int, fps: int) -> None:
        self._want_serial, self.width, self.height, self.fps = serial, width, height, fps
        self._pipe = None
        self._profile = None

    def start(self) -> None:
        rs = _rs()
        cfg = rs.config()
        if self._want_serial:
            cfg.enable_device(self._want_serial)
        cfg.enable_stream(rs.stream.depth, self.width, self.height, rs.format.z16, self.fps)
        cfg.enable_stream(rs.stream.color, self.width, self.height, rs.format.rgb8, self.fps)
        self._pipe = rs.pipeline()
        self._profile = self._pipe.start(cfg)

    def wait(self, timeout_ms: int):
        return self._pipe.wait_for_frames(timeout_ms)

    def stop(self) -> None:
        pipe, self._pipe = self._pipe, None
        if pipe is not None:
            pipe.stop()

    @property
    def depth_scale(self) -> float:
        return float(self._profile.get_device().first_depth_sensor().get_depth_scale())

    @property
    def color_intrinsics(self):
        rs = _rs()
        return self._profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()

    @property
    def serial(self) -> str:
        rs = _rs()
        return str(self._profile.get_device().get_info(rs.camera_info.serial_number))


def _pose_matrix(name: str, pose: Any) -> np.ndarray:
    if pose is None:
        return np.eye(4)
    try:
        arr = np.loadtxt(str(Path(pose)), ndmin=2) if isinstance(pose, (str, Path)) else np.asarray(pose, float)
    except (OSError, ValueError) as exc:
        raise DeviceFault(name, "configure", f"cannot read pose {pose!r}: {exc}") from exc
    if arr.size != 16 or not np.all(np.isfinite(arr)):
        raise DeviceFault(name, "configure", f"pose must be 4x4 (16 numbers), got shape {arr.shape}")
    return arr.reshape(4, 4)


class RealSenseCamera(RGBDCamera):
    OPTIONS = {
        "serial": Option(str, None, "the camera's serial number (default: the first one found)"),
        "width": Option(int, 640, "stream width, pixels"),
        "height": Option(int, 480, "stream height, pixels"),
        "fps": Option(int, 30, "frames per second"),
        "pose": Option((str, list), None, "camera-to-world 4x4: a file, or 16 numbers row by row (default identity)"),
        "timeout": Option((int, float), 1.0, "seconds to wait for a frameset"),
        "align": Option(bool, True, "align depth to the colour stream"),
    }

    def __init__(self, name: str, serial: str | None = None, *, width: int = 640, height: int = 480, fps: int = 30,
                 pose: Any = None, timeout: float = 1.0, align: bool = True, source: FrameSource | None = None) -> None:
        super().__init__(name)
        self._want_serial = serial
        self.width, self.height, self.fps = int(width), int(height), int(fps)
        self.timeout = float(timeout)
        self.align = bool(align)
        self._pose_option = pose
        self._source = source
        self._started = False
        self._aligner = None
        self._K: Intrinsics | None = None
        self._pose_matrix = np.eye(4)
        self._depth_scale = 1e-3
        self._serial = serial or ""

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "RealSenseCamera":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "serial"}
        return cls(name, options.get("serial"), **kw)

    @property
    def serial(self) -> str:
        return self._serial

    def _on_configure(self) -> None:
        self._pose_matrix = _pose_matrix(self.name, self._pose_option)
        try:
            rs = _rs()
        except ImportError as exc:
            raise DeviceFault(self.name, "configure", str(exc)) from exc
        if self._source is None:
            self._source = PipelineSource(self._want_serial, self.width, self.height, self.fps)
        try:
            self._source.start()
            self._started = True
            self._depth_scale = float(self._source.depth_scale)
            i = self._source.color_intrinsics
            self._serial = self._source.serial or self._serial
        except RuntimeError as exc:
            raise DeviceDisconnected(self.name, "configure", f"RealSense: {exc}") from exc
        self._K = Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy))
        self._aligner = rs.align(rs.stream.color) if self.align else None

    def _on_close(self) -> None:
        if self._source is not None and self._started:
            self._started = False
            try:
                self._source.stop()
            except RuntimeError:
                pass

    def _capture(self) -> RGBDFrame:
        rs = _rs()
        deadline = time.monotonic() + self.timeout
        while True:  # a syncer may hand out a frameset before both streams are in it
            left_ms = int((deadline - time.monotonic()) * 1000)
            if left_ms <= 0:
                raise DeviceTimeout(self.name, "capture", "RealSense: no frameset with depth and colour in time")
            try:
                frames = self._source.wait(left_ms)
            except RuntimeError as exc:
                raise DeviceTimeout(self.name, "capture", f"RealSense: {exc}") from exc
            try:
                if self._aligner is not None and frames.get_depth_frame() and frames.get_color_frame():
                    frames = self._aligner.process(frames)
                depth_frame, color_frame = frames.get_depth_frame(), frames.get_color_frame()
            except RuntimeError as exc:
                raise ProtocolError(self.name, "capture", f"RealSense frameset: {exc}") from exc
            if depth_frame and color_frame:
                break
        depth = np.asanyarray(depth_frame.get_data())
        color = np.asanyarray(color_frame.get_data())
        fmt = color_frame.get_profile().format()
        if depth.dtype != np.uint16 or depth.ndim != 2 or color.ndim != 3 or color.shape[2] != 3:
            raise ProtocolError(self.name, "capture", f"unexpected frames: depth {depth.shape} {depth.dtype}, "
                                                      f"colour {color.shape} {color.dtype}")
        if fmt == rs.format.bgr8:
            color = color[..., ::-1]
        elif fmt != rs.format.rgb8:
            raise ProtocolError(self.name, "capture", f"colour format {fmt} is not rgb8 / bgr8")
        assert self._K is not None
        return RGBDFrame(np.ascontiguousarray(color).copy(), depth.astype(np.float32) * np.float32(self._depth_scale),
                         self._K, self._pose_matrix.copy(), time.monotonic(), self.serial)

    def _intrinsics(self) -> Intrinsics:
        assert self._K is not None
        return self._K

    def _pose(self) -> np.ndarray:
        return self._pose_matrix.copy()
