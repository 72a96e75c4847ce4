"""The README's pictures of the sim cell: a capture of the tote and the recognition station's views.

    .venv/bin/python -m sim.pictures [--seed 7] [--out docs/images]

writes `sim-capture.png` (the two tote cameras' colour and depth, through the SR300-like
camera model; depth shown near = bright, no depth = black) and `sim-recognition.png`
(an item held at the station, seen by its four cameras), for the default demo's scene.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from sim.arc_items import arc_object_set, read_items
from sim.datagen.recognition import _hold_at
from sim.layout import default_layout
from sim.world import SimWorld


def depth_picture(depth: np.ndarray, near: float = 0.55, far: float = 0.8) -> np.ndarray:
    """Depth as grey RGB: near bright, far dark, no depth black."""
    grey = np.clip((far - depth) / (far - near), 0.0, 1.0) * 205 + 50
    grey[depth <= 0] = 0
    return np.repeat(grey.astype(np.uint8)[..., None], 3, axis=2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--objects", type=int, default=10)
    ap.add_argument("--out", type=Path, default=Path("docs/images"))
    args = ap.parse_args(argv)
    world = SimWorld(default_layout(), arc_object_set(read_items(), args.seed, args.objects), seed=args.seed,
                     camera_noise=True)
    try:
        tiles = []
        for cam in ("tote-0", "tote-1"):
            color, depth = world.render(cam)
            tiles.append(np.vstack([color, depth_picture(depth)]))
        capture = np.hstack(tiles)
        name = sorted(world.objects)[0]
        rng = np.random.default_rng(args.seed)
        tcp = np.asarray(world.layout.station.present_point, dtype=float)
        _hold_at(world.client, world.body_of(name), tcp, rng)
        views = [world.render(f"recognition-{k}")[0] for k in range(4)]
        station = np.vstack([np.hstack(views[:2]), np.hstack(views[2:])])
    finally:
        world.close()
    args.out.mkdir(parents=True, exist_ok=True)
    half = lambda img: cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)  # noqa: E731
    cv2.imwrite(str(args.out / "sim-capture.png"), cv2.cvtColor(half(capture), cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(args.out / "sim-recognition.png"), cv2.cvtColor(half(station), cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out / 'sim-capture.png'} and {args.out / 'sim-recognition.png'} (held: {name})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
