"""Reading the affordance data sets that `pickfirst sim datagen` writes (docs/datagen.md).

One folder per split, ARC-style names: view samples "<scene>-<camera>" (the
suction-based-grasping-dataset's color-input/, depth-input/, color-background/,
depth-background/, camera-intrinsics/, camera-pose/, label/) and scenes "<scene>"
(heightmap-color/, heightmap-depth/ as the parallel-jaw-grasping-dataset, grasp-label/
JSON, scene/ JSON with the heightmap grid and the views), listed in scenes.txt.

An incomplete folder is refused before anything is computed, with one error naming
every missing file (FileNotFoundError); a file that is there but malformed raises
PerceptionInputError naming it. `write_heightmap` completes a scene with its fused
heightmap (the generator, in `sim`, cannot: it does not import perception).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.geometry import ARC_DEPTH_SCALE, load_color_png, load_depth_png, load_matrix, validate_view
from perception.heightmap import fuse_heightmap
from perception.metrics import LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED, GraspLabel
from perception.types import Bounds, CameraView, Heightmap

FORMAT = "pickfirst-affordance-dataset/1"
SCENE_LIST = "scenes.txt"
#: (folder, suffix) of the files of each view sample, and of each scene.
VIEW_FILES = (("color-input", ".png"), ("depth-input", ".png"), ("color-background", ".png"),
              ("depth-background", ".png"), ("camera-intrinsics", ".txt"), ("camera-pose", ".txt"), ("label", ".png"))
SCENE_FILES = (("scene", ".json"), ("grasp-label", ".json"))
HEIGHTMAP_FILES = (("heightmap-color", ".png"), ("heightmap-depth", ".png"))
#: How many missing files an error names before "and N more".
MAX_NAMED = 8


@dataclass(frozen=True)
class SceneInfo:
    """What scene/<scene>.json says about the scene's geometry and views."""

    scene: str
    samples: tuple[str, ...]  # the view samples, "<scene>-<camera>"
    bounds: Bounds  # the heightmap volume
    resolution: float
    shape: tuple[int, int]  # heightmap (rows, cols)
    suction_trials: int
    path: Path


@dataclass
class SuctionSample:
    """One labelled view: the capture, its empty-bin background, the suction label image."""

    name: str
    view: CameraView
    background: CameraView
    label: np.ndarray  # (H, W) uint8: 0 bad, 128 good, 255 unlabelled


def split_folder(root: str | Path, split: str) -> Path:
    """`root/split`, checked to be a split folder (it and its scenes.txt exist)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no such data-set folder")
    folder = root / split
    if not folder.is_dir():
        present = sorted(p.name for p in root.iterdir() if (p / SCENE_LIST).is_file())
        raise FileNotFoundError(f"{root}: no split folder {split!r} (splits here: {present or 'none'})")
    if not (folder / SCENE_LIST).is_file():
        raise FileNotFoundError(f"{folder}: missing {SCENE_LIST} (the list of the split's scenes)")
    return folder


def scene_ids(folder: Path) -> list[str]:
    """The scenes listed in a split folder's scenes.txt."""
    ids = [line.strip() for line in (folder / SCENE_LIST).read_text(encoding="utf-8").splitlines()]
    return [s for s in ids if s]


def check_split(root: str | Path, split: str, heightmaps: bool = True) -> tuple[Path, list[str]]:
    """(split folder, scene ids) once every file the evaluation reads is there; else one
    FileNotFoundError naming the missing files (relative to the split folder)."""
    folder = split_folder(root, split)
    scenes = scene_ids(folder)
    if not scenes:
        raise FileNotFoundError(f"{folder}: {SCENE_LIST} lists no scenes")
    missing: list[str] = []
    for scene in scenes:
        for sub, suffix in SCENE_FILES + (HEIGHTMAP_FILES if heightmaps else ()):
            if not (folder / sub / f"{scene}{suffix}").is_file():
                missing.append(f"{sub}/{scene}{suffix}")
        scene_file = folder / "scene" / f"{scene}.json"
        samples = read_scene(folder, scene).samples if scene_file.is_file() else ()
        for sample in samples:
            for sub, suffix in VIEW_FILES:
                if not (folder / sub / f"{sample}{suffix}").is_file():
                    missing.append(f"{sub}/{sample}{suffix}")
    if missing:
        more = f" and {len(missing) - MAX_NAMED} more" if len(missing) > MAX_NAMED else ""
        absent = sorted({m.split("/")[0] for m in missing if not (folder / m.split("/")[0]).is_dir()})
        folders = f" (no folder {', '.join(a + '/' for a in absent)})" if absent else ""
        raise FileNotFoundError(
            f"{folder}: incomplete data set{folders}: missing {', '.join(missing[:MAX_NAMED])}{more}")
    return folder, scenes


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"missing {path}") from None
    except json.JSONDecodeError as exc:
        raise PerceptionInputError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise PerceptionInputError(f"{path}: expected a {FORMAT!r} file, got format {data.get('format')!r}"
                                   if isinstance(data, dict) else f"{path}: expected a JSON object")
    return data


def read_scene(folder: Path, scene: str) -> SceneInfo:
    """scene/<scene>.json: the heightmap grid and the scene's view samples."""
    path = folder / "scene" / f"{scene}.json"
    data = _json(path)
    try:
        hm = data["heightmap"]
        b = hm["bounds"]
        bounds = Bounds(tuple(b["x"]), tuple(b["y"]), tuple(b["z"]))
        info = SceneInfo(scene, tuple(v["sample"] for v in data["views"]), bounds, float(hm["resolution"]),
                         (int(hm["shape"][0]), int(hm["shape"][1])), len(data.get("suction_trials", [])), path)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise PerceptionInputError(f"{path}: expected heightmap.bounds/resolution/shape and views[].sample ({exc!r})") from exc
    return info


def _read_label(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read label image {path}")
    if img.ndim != 2 or img.dtype != np.uint8:
        raise PerceptionInputError(f"{path}: expected an 8-bit single-channel label PNG, got {img.shape} {img.dtype}")
    bad = ~np.isin(img, (LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED))
    if bad.any():
        raise PerceptionInputError(f"{path}: expected only 0, 128 and 255, found {sorted(np.unique(img[bad]))[:5]}")
    return img


def _view(folder: Path, sample: str, color_dir: str, depth_dir: str) -> CameraView:
    view = CameraView(color=load_color_png(folder / color_dir / f"{sample}.png"),
                      depth=load_depth_png(folder / depth_dir / f"{sample}.png"),
                      K=load_matrix(folder / "camera-intrinsics" / f"{sample}.txt", (3, 3)),
                      cam_to_world=load_matrix(folder / "camera-pose" / f"{sample}.txt", (4, 4)))
    return validate_view(view, str(folder / color_dir / sample))


def read_view_sample(folder: Path, sample: str) -> SuctionSample:
    """The capture, background and suction label of view sample "<scene>-<camera>"."""
    view = _view(folder, sample, "color-input", "depth-input")
    background = _view(folder, sample, "color-background", "depth-background")
    label = _read_label(folder / "label" / f"{sample}.png")
    if label.shape != view.depth.shape:
        raise PerceptionInputError(f"{folder / 'label' / sample}.png: expected the view's size {view.depth.shape}, "
                                   f"got {label.shape}")
    return SuctionSample(sample, view, background, label)


def read_views(folder: Path, info: SceneInfo) -> tuple[list[CameraView], list[CameraView]]:
    samples = [read_view_sample(folder, s) for s in info.samples]
    return [s.view for s in samples], [s.background for s in samples]


def fuse_scene_heightmap(folder: Path, info: SceneInfo) -> Heightmap:
    """The scene's heightmap fused from its saved views and backgrounds (fuse_heightmap defaults)."""
    views, backgrounds = read_views(folder, info)
    return fuse_heightmap(views, backgrounds, info.bounds, resolution=info.resolution)


def write_heightmap(folder: str | Path, scene: str) -> Heightmap:
    """Fuse the scene's heightmap and write heightmap-color/<scene>.png (RGB) and
    heightmap-depth/<scene>.png (height above the floor, uint16 in 0.1 mm)."""
    folder = Path(folder)
    info = read_scene(folder, scene)
    hm = fuse_scene_heightmap(folder, info)
    for sub in ("heightmap-color", "heightmap-depth"):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    height = np.clip(np.round(hm.height.astype(np.float64) * ARC_DEPTH_SCALE), 0, 65535).astype(np.uint16)
    for path, img in ((folder / "heightmap-color" / f"{scene}.png", cv2.cvtColor(hm.color, cv2.COLOR_RGB2BGR)),
                      (folder / "heightmap-depth" / f"{scene}.png", height)):
        if not cv2.imwrite(str(path), img):
            raise OSError(f"could not write {path}")
    return hm


def read_heightmap(folder: Path, info: SceneInfo) -> Heightmap:
    """The saved heightmap of a scene. Only colour and height are stored: `foreground` is
    taken as height > 0, `observed` as everywhere, `filled` as nowhere."""
    color = load_color_png(folder / "heightmap-color" / f"{info.scene}.png")
    height = load_depth_png(folder / "heightmap-depth" / f"{info.scene}.png")
    for name, arr in (("heightmap-color", color[..., 0]), ("heightmap-depth", height)):
        if arr.shape != info.shape:
            raise PerceptionInputError(f"{folder / name / info.scene}.png: expected {info.shape} cells "
                                       f"(scene/{info.scene}.json), got {arr.shape}")
    return Heightmap(color=color, height=height, foreground=height > 0, observed=np.ones(info.shape, bool),
                     filled=np.zeros(info.shape, bool), bounds=info.bounds, resolution=info.resolution)


def read_grasp_labels(folder: Path, scene: str) -> list[GraspLabel]:
    """grasp-label/<scene>.json: every tried grasp as a GraspLabel (pixel (col, row), angle, good)."""
    path = folder / "grasp-label" / f"{scene}.json"
    data = _json(path)
    try:
        return [GraspLabel((float(g["pixel"][0]), float(g["pixel"][1])), float(g["angle"]), bool(g["good"]))
                for g in data["grasps"]]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise PerceptionInputError(f"{path}: expected grasps[] with pixel [col, row], angle and good ({exc!r})") from exc
