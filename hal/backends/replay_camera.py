"""A camera that serves recorded RGB-D frames (`backend = "replay"`).

Reads the layout of the ARC 2017 captures (../shared/data/arc2017, see its README):
``<stem>.color.png`` (8-bit RGB), ``<stem>.depth.png`` (16-bit, 0.1 mm: metres =
value * depth_scale, 0 = missing), ``camera-<N>.intrinsics.txt`` (3x3 K) and
``camera-<N>.pose.txt`` (4x4 camera-to-world) for a stem ending in ``-<N>``; else the
folder's only ``*intrinsics.txt`` and an identity pose. `stem` may be a list: each
capture serves the next one, cycling. Perception thus runs on real captures through
the HAL, exactly as on a live camera.
"""
from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from hal.errors import DeviceFault, ProtocolError
from hal.interfaces import RGBDCamera
from hal.registry import BackendContext, Option
from hal.types import Intrinsics, RGBDFrame

ARC_DEPTH_SCALE = 1e-4  # metres per depth unit (0.1 mm)


def _index(stem: str) -> str | None:
    m = re.search(r"-(\d+)$", stem)
    return m.group(1) if m else None


class ReplayCamera(RGBDCamera):
    OPTIONS = {
        "folder": Option(str, doc="folder of recorded frames, e.g. ../shared/data/arc2017/two-view-bin"),
        "stem": Option((str, list), "input-0", "frame name(s): '<stem>.color.png' / '<stem>.depth.png'"),
        "intrinsics": Option(str, None, "K file in the folder (default camera-<N>.intrinsics.txt or the only one)"),
        "pose": Option(str, None, "pose file in the folder (default camera-<N>.pose.txt, else identity)"),
        "depth_scale": Option((int, float), ARC_DEPTH_SCALE, "metres per depth PNG unit"),
        "serial": Option(str, None, "serial number to report (default replay-<folder>-<stem>)"),
    }

    def __init__(self, name: str, folder: str | Path, stem: str | list[str] = "input-0", *,
                 intrinsics: str | None = None, pose: str | None = None, depth_scale: float = ARC_DEPTH_SCALE,
                 serial: str | None = None) -> None:
        super().__init__(name)
        self.folder = Path(folder)
        self.stems = [stem] if isinstance(stem, str) else [str(s) for s in stem]
        if not self.stems:
            raise ValueError("stem list is empty")
        self.intrinsics_file, self.pose_file = intrinsics, pose
        self.depth_scale = float(depth_scale)
        self._serial = serial or f"replay-{self.folder.name}-{self.stems[0]}"
        self._frames: list[tuple[np.ndarray, np.ndarray]] = []
        self._K: Intrinsics | None = None
        self._pose_matrix = np.eye(4)
        self._next = 0

    @classmethod
    def from_config(cls, name: str, options: dict[str, Any], context: BackendContext) -> "ReplayCamera":
        kw = {k: options[k] for k in cls.OPTIONS if k in options and options[k] is not None and k != "folder"}
        return cls(name, options["folder"], **kw)

    @property
    def serial(self) -> str:
        return self._serial

    # -- loading ------------------------------------------------------------------------
    def _matrix(self, path: Path, shape: tuple[int, int]) -> np.ndarray:
        try:
            arr = np.loadtxt(str(path), dtype=np.float64, ndmin=2)
        except (OSError, ValueError) as exc:
            raise ProtocolError(self.name, "configure", f"cannot read matrix {path}: {exc}") from exc
        if arr.size != shape[0] * shape[1]:
            raise ProtocolError(self.name, "configure", f"{path}: expected a {shape} matrix, got {arr.shape}")
        return arr.reshape(shape)

    def _image(self, path: Path, depth: bool) -> np.ndarray:
        import cv2

        if not path.is_file():
            raise DeviceFault(self.name, "configure", f"no recorded frame {path}")
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ProtocolError(self.name, "configure", f"{path} is not a readable image")
        if depth:
            if img.ndim != 2 or img.dtype != np.uint16:
                raise ProtocolError(self.name, "configure", f"{path}: expected 16-bit depth, got {img.shape} {img.dtype}")
            return img.astype(np.float32) * np.float32(self.depth_scale)
        if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
            raise ProtocolError(self.name, "configure", f"{path}: expected 8-bit colour, got {img.shape} {img.dtype}")
        return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB if img.shape[2] == 3 else cv2.COLOR_BGRA2RGB))

    def _on_configure(self) -> None:
        if not self.folder.is_dir():
            raise DeviceFault(self.name, "configure", f"no folder {self.folder}")
        idx = _index(self.stems[0])
        if self.intrinsics_file is not None:
            k_path = self.folder / self.intrinsics_file
        elif idx is not None and (self.folder / f"camera-{idx}.intrinsics.txt").is_file():
            k_path = self.folder / f"camera-{idx}.intrinsics.txt"
        else:
            found = sorted(self.folder.glob("*intrinsics.txt"))
            if len(found) != 1:
                raise DeviceFault(self.name, "configure",
                                  f"{self.folder}: cannot pick an intrinsics file, found {[f.name for f in found]}")
            k_path = found[0]
        if self.pose_file is not None:
            self._pose_matrix = self._matrix(self.folder / self.pose_file, (4, 4))
        elif idx is not None and (self.folder / f"camera-{idx}.pose.txt").is_file():
            self._pose_matrix = self._matrix(self.folder / f"camera-{idx}.pose.txt", (4, 4))
        else:
            self._pose_matrix = np.eye(4)
        frames = []
        for stem in self.stems:
            color = self._image(self.folder / f"{stem}.color.png", depth=False)
            depth = self._image(self.folder / f"{stem}.depth.png", depth=True)
            if color.shape[:2] != depth.shape:
                raise ProtocolError(self.name, "configure", f"{stem}: colour {color.shape[:2]} and depth {depth.shape} differ")
            frames.append((color, depth))
        K = self._matrix(k_path, (3, 3))
        h, w = frames[0][1].shape
        self._K = Intrinsics(w, h, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
        self._frames = frames
        self._next = 0

    def _on_close(self) -> None:
        self._frames = []

    # -- role hooks ---------------------------------------------------------------------
    def _capture(self) -> RGBDFrame:
        color, depth = self._frames[self._next]
        self._next = (self._next + 1) % len(self._frames)
        assert self._K is not None
        return RGBDFrame(color.copy(), depth.copy(), self._K, self._pose_matrix.copy(), time.monotonic(), self.serial)

    def _intrinsics(self) -> Intrinsics:
        assert self._K is not None
        return self._K

    def _pose(self) -> np.ndarray:
        return self._pose_matrix.copy()
