"""Pictures of a tick, drawn from blackboard values into `runs/<id>/artifacts/`.

The recorder calls `ArtifactRenderer.render` after a tick that wrote one of the keys
below; nothing is drawn in other ticks, so the cost is a few milliseconds per attempt.

* `tick-NNNN-affordance.png`, when `/task/heightmap`, `/task/proposals` or
  `/task/decision` was written: the fused heightmap of the source seen from above
  (+x right, +y up), with the suction affordance of the proposals as a heat overlay
  (proposals are sampled every few pixels over each view's affordance map, so their
  scores splatted on the heightmap grid show the map), the planner's alternatives
  ringed and numbered (1 = the chosen proposal, in white; circle = suction-down,
  square = suction-side) and this tick's attempts marked green (sealed) or red (failed).
* `tick-NNNN-recognition-K.png`, when `/task/recognition_frames` was written: the
  held object cut out of recognition camera K (depth nearer than the tool centre point,
  as `Recognize` does), with the recognition result as its caption.

Each artifact is reported as `{"kind", "path", "caption"}` with `path` relative to the
trace's directory. Drawing never fails a run: an error becomes `{"kind", "error"}`.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

log = logging.getLogger(__name__)

NS = "/task/"
AFFORDANCE_KEYS = frozenset({NS + "heightmap", NS + "proposals", NS + "decision"})
RECOGNITION_KEYS = frozenset({NS + "recognition_frames"})
SCALE = 2  # heightmap cells are drawn 2 x 2 pixels
SPLAT_RADIUS_M = 0.008  # a proposal stands for the affordance this far around it
CROP_MIN_SIDE = 96


class ArtifactRenderer:
    def __init__(self, folder: Path, base: Path) -> None:
        self.folder = Path(folder)
        self.base = Path(base)
        self._made_folder = False

    def _path(self, name: str) -> tuple[Path, str]:
        if not self._made_folder:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._made_folder = True
        path = self.folder / name
        try:
            rel = path.relative_to(self.base).as_posix()
        except ValueError:
            rel = str(path)
        return path, rel

    def render(self, tick: int, written: set[str], storage: Mapping[str, Any],
               events: list[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        if written & AFFORDANCE_KEYS and storage.get(NS + "heightmap") is not None:
            out.extend(self._guarded("affordance", self._affordance, tick, written, storage, events))
        if written & RECOGNITION_KEYS and storage.get(NS + "recognition_frames"):
            out.extend(self._guarded("recognition", self._recognition, tick, written, storage, events))
        return out

    def _guarded(self, kind: str, fn, *args) -> list[dict[str, Any]]:
        try:
            return fn(*args)
        except Exception as exc:  # a picture is never worth a failed run
            log.warning("trace artifact %s: %s", kind, exc)
            return [{"kind": kind, "error": f"{type(exc).__name__}: {exc}"[:300]}]

    # -- affordance on the heightmap ------------------------------------------------------
    def _affordance(self, tick: int, written: set[str], storage: Mapping[str, Any], events) -> list[dict[str, Any]]:
        hm = storage[NS + "heightmap"]
        # values written in an earlier tick are stale: draw only this tick's
        proposals = list(storage.get(NS + "proposals") or []) if NS + "proposals" in written else []
        decision = storage.get(NS + "decision") if NS + "decision" in written else None
        rows, cols = hm.height.shape
        x0, y0, res = hm.bounds.x[0], hm.bounds.y[0], hm.resolution

        def cell(p) -> tuple[float, float]:
            pos = np.asarray(p, dtype=float)
            return (pos[0] - x0) / res - 0.5, (pos[1] - y0) / res - 0.5  # (col, row)

        heat = np.zeros((rows, cols), np.float32)
        radius = max(int(round(SPLAT_RADIUS_M / res)), 1)
        for p in sorted(proposals, key=lambda p: float(p.score)):
            c, r = cell(p.position)
            cv2.circle(heat, (int(round(c)), int(round(r))), radius, float(p.score), -1)
        if proposals:
            heat = cv2.GaussianBlur(heat, (0, 0), radius / 2.0)
        base = cv2.cvtColor(np.ascontiguousarray(hm.color), cv2.COLOR_RGB2BGR).astype(np.float32)
        base[~(hm.observed | hm.filled)] = 40.0
        top = float(heat.max())
        if top > 0:
            level = np.clip(heat * np.float32(1.0 / top), 0, 1)
            colour = _jet()[(level * 255).astype(np.uint8)]  # cv2.applyColorMap costs ~15 ms a call
            alpha = (level * np.float32(0.65))[..., None]
            base = base * (1 - alpha) + colour * alpha
        img = cv2.resize(np.flipud(base.astype(np.uint8)), None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_NEAREST)

        def pixel(p) -> tuple[int, int]:
            c, r = cell(p)
            return int(round((c + 0.5) * SCALE)), int(round((rows - 0.5 - r) * SCALE))

        alternatives = list(getattr(decision, "alternatives", None) or [])
        for rank in range(len(alternatives) - 1, -1, -1):
            p = alternatives[rank]
            u, v = pixel(p.position)
            colour = (255, 255, 255) if rank == 0 else (255, 255, 0)
            thick = 2
            if getattr(p, "primitive", "") == "suction-side":
                cv2.rectangle(img, (u - 9, v - 9), (u + 9, v + 9), colour, thick)
            else:
                cv2.circle(img, (u, v), 10, colour, thick)
            cv2.putText(img, str(rank + 1), (u + 11, v - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        for kind, data in events:
            if kind != "attempt" or "position" not in data:
                continue
            u, v = pixel(data["position"])
            if data.get("success"):
                cv2.circle(img, (u, v), 4, (0, 220, 0), -1)
            else:
                cv2.line(img, (u - 5, v - 5), (u + 5, v + 5), (0, 0, 255), 2)
                cv2.line(img, (u - 5, v + 5), (u + 5, v - 5), (0, 0, 255), 2)
        if alternatives:
            best = alternatives[0]
            caption = (f"{len(proposals)} proposals; chosen {best.primitive} {float(best.score):.2f}"
                       f" at ({', '.join(f'{float(v):.3f}' for v in np.asarray(best.position)[:3])})")
        elif proposals:
            caption = f"{len(proposals)} proposals, none chosen"
        else:
            caption = "no proposals"
        path, rel = self._path(f"tick-{tick:04d}-affordance.png")
        _write_png(path, img)
        return [{"kind": "affordance", "path": rel, "caption": caption}]

    # -- recognition crops ----------------------------------------------------------------
    def _recognition(self, tick: int, written: set[str], storage: Mapping[str, Any], events) -> list[dict[str, Any]]:
        from perception.held import crop, held_object_mask
        from trees.perceive import frame_to_view

        frames = storage[NS + "recognition_frames"]
        tcp = storage.get(NS + "tcp_at_capture")
        result = storage.get(NS + "recognition") if NS + "recognition" in written else None
        label = ""
        if result is not None:
            label = f"{getattr(result, 'name', None) or 'unknown'} ({float(getattr(result, 'confidence', 0.0)):.2f})"
        out = []
        for k, frame in enumerate(frames):
            view = frame_to_view(frame)
            image = view.color
            note = "whole frame (no tool position)"
            if tcp is not None:
                mask = held_object_mask(view, tcp)
                if mask.sum() >= 30:
                    image, _ = crop(view.color, mask)
                    note = f"{int(mask.sum())} object pixels"
                else:
                    note = "object not visible"
            bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
            side = min(bgr.shape[:2])
            if 0 < side < CROP_MIN_SIDE:
                f = int(np.ceil(CROP_MIN_SIDE / side))
                bgr = cv2.resize(bgr, None, fx=f, fy=f, interpolation=cv2.INTER_NEAREST)
            path, rel = self._path(f"tick-{tick:04d}-recognition-{k}.png")
            _write_png(path, bgr)
            caption = f"camera {k}: {note}" + (f"; recognized {label}" if label else "")
            out.append({"kind": "recognition", "path": rel, "caption": caption})
        return out


_JET: np.ndarray | None = None


def _jet() -> np.ndarray:
    """(256, 3) float32 BGR of OpenCV's JET colour map, made once."""
    global _JET
    if _JET is None:
        ramp = np.arange(256, dtype=np.uint8).reshape(256, 1)
        _JET = cv2.applyColorMap(ramp, cv2.COLORMAP_JET).reshape(256, 3).astype(np.float32)
    return _JET


def _write_png(path: Path, bgr: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError(f"could not encode {path.name}")
    path.write_bytes(data.tobytes())
