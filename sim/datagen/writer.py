"""The data set's files (layout in docs/datagen.md), written deterministically.

Per split folder, ARC-style names: sample "<scene>-<camera>" for the views
(suction-based-grasping-dataset), "<scene>" for the heightmap and grasps
(parallel-jaw-grasping-dataset). PNGs through OpenCV; text matrices with a fixed
format; JSON with sorted keys and rounded floats, so the same scene gives the same
bytes.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

#: Version tag of the layout, in dataset.json and every scene file.
FORMAT = "pickfirst-affordance-dataset/1"
#: Depth and height PNGs: uint16 in units of 0.1 mm (the ARC convention).
DEPTH_SCALE = 10000.0
VIEW_FOLDERS = ("color-input", "depth-input", "color-background", "depth-background", "camera-intrinsics",
                "camera-pose", "label", "label-seal")
SCENE_FOLDERS = ("scene", "grasp-label")
SCENE_LIST = "scenes.txt"
DATASET_FILE = "dataset.json"
DIGITS = 6  # decimals kept for floats in JSON


def rounded(value: Any) -> Any:
    """`value` with floats rounded to DIGITS and arrays as lists: stable JSON."""
    if isinstance(value, dict):
        return {str(k): rounded(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    if isinstance(value, np.ndarray):
        return rounded(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = round(float(value), DIGITS)
        return 0.0 if v == 0 else v  # no "-0.0"
    return value


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rounded(data), indent=1, sort_keys=True) + "\n", encoding="utf-8")


def _png(path: Path, image: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def write_color(path: Path, rgb: np.ndarray) -> None:
    _png(path, cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2BGR))


def write_depth(path: Path, metres: np.ndarray) -> None:
    """16-bit PNG in 0.1 mm; 0 stays 0 (no reading); beyond 6.5535 m saturates."""
    d = np.nan_to_num(np.asarray(metres, np.float64), nan=0.0)
    _png(path, np.clip(np.round(d * DEPTH_SCALE), 0, 65535).astype(np.uint16))


def write_label(path: Path, label: np.ndarray) -> None:
    _png(path, np.asarray(label, np.uint8))


def write_matrix(path: Path, m: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [" ".join(f"{float(x):.9f}" for x in row) for row in np.asarray(m, np.float64)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")


def write_view(split_dir: Path, sample: str, color: np.ndarray, depth: np.ndarray, bg_color: np.ndarray,
               bg_depth: np.ndarray, K: np.ndarray, cam_to_world: np.ndarray, label: np.ndarray) -> None:
    """All files of one view sample "<scene>-<camera>"."""
    write_color(split_dir / "color-input" / f"{sample}.png", color)
    write_depth(split_dir / "depth-input" / f"{sample}.png", depth)
    write_color(split_dir / "color-background" / f"{sample}.png", bg_color)
    write_depth(split_dir / "depth-background" / f"{sample}.png", bg_depth)
    write_matrix(split_dir / "camera-intrinsics" / f"{sample}.txt", K)
    write_matrix(split_dir / "camera-pose" / f"{sample}.txt", cam_to_world)
    write_label(split_dir / "label" / f"{sample}.png", label)


def write_scene_list(split_dir: Path) -> list[str]:
    """scenes.txt: every scene with a scene file, sorted, one per line."""
    scenes = sorted(f.stem for f in (split_dir / "scene").glob("*.json"))
    (split_dir / SCENE_LIST).write_text("".join(f"{s}\n" for s in scenes), encoding="utf-8")
    return scenes


def update_dataset_file(root: Path, split: str, entry: dict) -> None:
    """dataset.json: the format, and per split how it was made (seed, settings, pool, scenes)."""
    path = root / DATASET_FILE
    data = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    data["format"] = FORMAT
    data.setdefault("splits", {})[split] = entry
    write_json(path, data)
