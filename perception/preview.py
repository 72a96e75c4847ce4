"""Render the ARC two-view sample through perception, for eyes: `python -m perception.preview OUTDIR`.

Writes to OUTDIR:
  heightmap_color.png     fused heightmap colour (top view)
  heightmap_height.png    height, 0..10 cm as a colour ramp (black = unobserved,
                          magenta = filled missing depth)
  heightmap_masks.png     green = foreground, red = filled, grey = unobserved
  suction_view{i}.png     colour image (half size) with the suction affordance
                          overlaid and the proposals inside the bin drawn (circle:
                          suction-down, square: suction-side; white = best), after
                          the same per-camera floor correction as the fusion
  heightmap_suction.png   the suction baseline on the heightmap (filled cells included)
  grasps.png              best grasp confidence over all angles on the (dimmed)
                          heightmap colour, and the 6 best grasp proposals (3 cm
                          apart) as finger pairs, numbered (white = best,
                          yellow = grasp-down, magenta = flush)

Images are posterised to 5 bits per channel so that they stay small enough for docs/.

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
from perception.geometry import load_arc_scene
from perception.grasp import grasp_affordance, grasp_proposals
from perception.heightmap import fuse_heightmap
from perception.suction import HEIGHTMAP_VIEW, heightmap_suction, suction_affordance, suction_proposals
from perception.types import FLUSH_GRASP, GRASP_DOWN, SUCTION_DOWN, Heightmap


def default_data_dir() -> Path:
    env = os.environ.get("PICKFIRST_ARC_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1].parent / "shared" / "data" / "arc2017"


def _bgr(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


def _posterize(img: np.ndarray, bits: int = 5) -> np.ndarray:
    """Keep the top `bits` of each channel: PNGs of photographs shrink ~3x, and the
    images stay well under 200 KB for the docs."""
    step = 1 << (8 - bits)
    return (img // step) * step + step // 2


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


def render_suction(color_rgb: np.ndarray, affordance: np.ndarray, proposals, scale: float = 1.0) -> np.ndarray:
    """BGR overlay of an affordance map (jet, alpha ~ affordance) and its proposals,
    resized by `scale` before the markers are drawn."""
    base = _bgr(color_rgb).astype(np.float32)
    heat = cv2.applyColorMap((np.clip(affordance, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET).astype(np.float32)
    top = max(float(affordance.max()), 1e-6)
    alpha = np.clip(affordance / top, 0, 1)[..., None] * 0.7
    out = (base * (1 - alpha) + heat * alpha).astype(np.uint8)
    if scale != 1.0:
        out = cv2.resize(out, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    for rank, p in enumerate(proposals):
        u, v = (int(round(q * scale)) for q in p.pixel)
        colour = (255, 255, 255) if rank == 0 else (0, 255, 255)
        if p.primitive == SUCTION_DOWN:
            cv2.circle(out, (u, v), 6, colour, 2)
        else:
            cv2.rectangle(out, (u - 5, v - 5), (u + 5, v + 5), colour, 2)
        if rank < 5:
            cv2.putText(out, f"{p.score:.2f}", (u + 8, v + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
    cv2.putText(out, f"affordance max {affordance.max():.2f}", (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    return out


def _top_point(hm: Heightmap, col: float, row: float, scale: int) -> tuple[int, int]:
    """Pixel of heightmap (col, row) in a `_top_view` image (rows flipped, scaled)."""
    rows = hm.height.shape[0]
    return int(round((col + 0.5) * scale - 0.5)), int(round((rows - 1 - row + 0.5) * scale - 0.5))


def render_grasps(hm: Heightmap, gmap, proposals, scale: int = 2, finger_thickness: float = 0.036,
                  finger_width: float = 0.06) -> np.ndarray:
    """BGR top view: the heightmap colour (dimmed), the best grasp confidence over all
    angles (jet, where > 0) and the proposals as two finger rectangles joined by the jaw
    line, numbered from 1 = best (white = best, yellow = grasp-down, magenta = flush)."""
    base = _top_view(_bgr(hm.color), scale).astype(np.float32) * 0.55
    best = np.maximum(gmap.confidence.max(axis=0), gmap.flush_confidence.max(axis=0))
    heat = _top_view(cv2.applyColorMap((np.clip(best, 0, 1) * 255).astype(np.uint8), cv2.COLORMAP_JET), scale)
    alpha = _top_view((best > 0).astype(np.float32) * 0.75, scale)[..., None]
    out = (base * (1 - alpha) + heat.astype(np.float32) * alpha).astype(np.uint8)
    res = hm.resolution
    for rank, p in reversed(list(enumerate(proposals))):
        col, row = p.pixel
        d = np.array([np.cos(p.angle), np.sin(p.angle)])  # jaw axis in (col, row) cells
        n = np.array([-d[1], d[0]])
        colour = (255, 255, 255) if rank == 0 else ((0, 255, 255) if p.primitive == GRASP_DOWN else (255, 0, 255))
        half_w, half_t = finger_width / 2 / res, finger_thickness / 2 / res
        centres = [np.array([col, row]) + sgn * (p.width / 2 / res + half_t) * d for sgn in (-1, 1)]
        if p.primitive == FLUSH_GRASP:  # the flat finger slides down the wall
            centres[0] = np.array([col, row]) - (p.width / 2 / res) * d
        for k, fc in enumerate(centres):
            t = 0.5 if (p.primitive == FLUSH_GRASP and k == 0) else half_t
            corners = [fc + a * half_w * n + b * t * d for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            poly = np.array([_top_point(hm, *q, scale) for q in corners], np.int32)
            cv2.polylines(out, [poly], True, colour, 2)
        cv2.line(out, _top_point(hm, *centres[0], scale), _top_point(hm, *centres[1], scale), colour, 1)
        cv2.putText(out, str(rank + 1), _top_point(hm, col + 2, row - 2, scale), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    colour, 1)
    cv2.putText(out, f"best grasp confidence {best.max():.2f}", (6, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (255, 255, 255), 1)
    return out


def render_heightmap_suction(hm: Heightmap, smap, proposals, scale: int = 2) -> np.ndarray:
    """BGR top view of a heightmap suction map (`suction.heightmap_suction`) and its proposals."""
    img = render_suction(np.flipud(hm.color), np.flipud(smap.affordance), [], scale=scale)
    for rank, p in enumerate(proposals):
        centre = _top_point(hm, *p.pixel, scale)
        colour = (255, 255, 255) if rank == 0 else (0, 255, 255)
        if p.primitive == SUCTION_DOWN:
            cv2.circle(img, centre, 6, colour, 2)
        else:
            cv2.rectangle(img, (centre[0] - 5, centre[1] - 5), (centre[0] + 5, centre[1] + 5), colour, 2)
        if rank < 5:
            cv2.putText(img, f"{p.score:.2f}", (centre[0] + 8, centre[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1)
    return img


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
    views, backgrounds, bounds = load_arc_scene(data)
    hm = fuse_heightmap(views, backgrounds, bounds)
    images = dict(render_heightmap(hm))
    for i, (view, bg) in enumerate(zip(views, backgrounds)):
        # Same per-camera floor correction as the fusion, so the bounds test holds.
        view = corrected_view(view, floor_correction(bg, bounds))
        smap = suction_affordance(view, bg)
        props = suction_proposals(smap, bounds=bounds, view_index=i)
        images[f"suction_view{i}.png"] = render_suction(view.color, smap.affordance, props, scale=0.5)
    hsm = heightmap_suction(hm)
    images["heightmap_suction.png"] = render_heightmap_suction(
        hm, hsm, suction_proposals(hsm, bounds=bounds, view_index=HEIGHTMAP_VIEW))
    gmap = grasp_affordance(hm)
    images["grasps.png"] = render_grasps(hm, gmap, grasp_proposals(gmap, max_proposals=6, min_distance_px=15))
    for name, img in images.items():
        cv2.imwrite(str(out_dir / name), _posterize(img), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {sorted(p.name for p in out_dir.glob('*.png'))} to {out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
