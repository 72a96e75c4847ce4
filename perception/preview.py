"""Render the ARC two-view sample through perception, for eyes: `python -m perception.preview OUTDIR`.

Writes to OUTDIR:
  heightmap_color.png     fused heightmap colour (top view)
  heightmap_height.png    height, 0..10 cm as a colour ramp (black = unobserved,
                          magenta = filled missing depth)
  heightmap_masks.png     green = foreground, red = filled, grey = unobserved
  suction_view{i}.png     colour image with the suction affordance overlaid and the
                          proposals inside the bin drawn (circle: suction-down,
                          square: suction-side; white = best), after the same
                          per-camera floor correction as the fusion

Heightmap images are drawn as seen from above: +x to the right, +y up (row 0 of the
array, y = y_min, is the bottom row of the picture).
Data: $PICKFIRST_ARC_DATA, else <repo>/../shared/data/arc2017.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import cv2
import numpy as np

from perception.floor import corrected_view, floor_correction
from perception.geometry import arc_bin_bounds, load_arc_bin_position, load_arc_view
from perception.heightmap import fuse_heightmap
from perception.suction import suction_affordance, suction_proposals
from perception.types import SUCTION_DOWN, Heightmap


def default_data_dir() -> Path:
    env = os.environ.get("PICKFIRST_ARC_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "arc2017"


def _bgr(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


def _top_view(img: np.ndarray, scale: int = 2) -> np.ndarray:
    return cv2.resize(np.flipud(img), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def render_heightmap(hm: Heightmap, max_height: float = 0.10) -> dict[str, np.ndarray]:
    """BGR images of a heightmap's colour, height and masks (top view, y up)."""
    ramp = (np.clip(hm.height / max_height, 0.0, 1.0) * 255).astype(np.uint8)
    height = cv2.applyColorMap(ramp, cv2.COLORMAP_TURBO)
    height[~hm.observed & ~hm.filled] = 0
    height[hm.filled] = (255, 0, 255)
    masks = np.zeros(hm.height.shape + (3,), np.uint8)
    masks[~hm.observed] = (90, 90, 90)
    masks[hm.foreground] = (0, 220, 0)
    masks[hm.filled] = (0, 0, 255)
    return {
        "heightmap_color.png": _top_view(_bgr(hm.color)),
        "heightmap_height.png": _top_view(height),
        "heightmap_masks.png": _top_view(masks),
    }


def render_suction(color_rgb: np.ndarray, affordance: np.ndarray, proposals) -> np.ndarray:
    """BGR overlay of an affordance map (jet, alpha ~ affordance) and its proposals."""
    base = _bgr(color_rgb).astype(np.float32)
    heat = cv2.applyColorMap((np.clip(affordance, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET).astype(np.float32)
    top = max(float(affordance.max()), 1e-6)
    alpha = np.clip(affordance / top, 0, 1)[..., None] * 0.7
    out = (base * (1 - alpha) + heat * alpha).astype(np.uint8)
    for rank, p in enumerate(proposals):
        u, v = p.pixel
        colour = (255, 255, 255) if rank == 0 else (0, 255, 255)
        if p.primitive == SUCTION_DOWN:
            cv2.circle(out, (u, v), 7, colour, 2)
        else:
            cv2.rectangle(out, (u - 6, v - 6), (u + 6, v + 6), colour, 2)
        cv2.putText(out, f"{p.score:.2f}", (u + 9, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
    cv2.putText(out, f"affordance max {affordance.max():.2f}", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
    return out


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        return 2
    out_dir = Path(args[0])
    data = default_data_dir() / "two-view-bin"
    if not data.is_dir():
        print(f"ARC data not found at {data}", file=sys.stderr)
        return 1
    out_dir.mkdir(parents=True, exist_ok=True)
    views = [load_arc_view(data, f"input-{i}") for i in (0, 1)]
    backgrounds = [load_arc_view(data, f"background-{i}") for i in (0, 1)]
    bounds = arc_bin_bounds(load_arc_bin_position(data))
    hm = fuse_heightmap(views, backgrounds, bounds)
    for name, img in render_heightmap(hm).items():
        cv2.imwrite(str(out_dir / name), img)
    for i, (view, bg) in enumerate(zip(views, backgrounds)):
        # Same per-camera floor correction as the fusion, so the bounds test holds.
        view = corrected_view(view, floor_correction(bg, bounds))
        smap = suction_affordance(view, bg)
        props = suction_proposals(smap, bounds=bounds, view_index=i)
        cv2.imwrite(str(out_dir / f"suction_view{i}.png"), render_suction(view.color, smap.affordance, props))
    print(f"wrote {sorted(p.name for p in out_dir.glob('*.png'))} to {out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
