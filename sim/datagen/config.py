"""What a data set is made of: its settings, the scenes' seeds, the cell and the grid.

A scene's seed is derived from the base seed, the split and the scene's index alone
(`scene_seed`), so scene i is the same whichever worker makes it and however many
scenes are asked for.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sim.layout import BinSpec, CellLayout
from sim.objects import pool_indices

SPLITS = ("train", "test")
#: Which object pool each split draws from: the test split holds out novel objects.
SPLIT_POOL = {"train": "known", "test": "novel"}
OBJECT_SETS = ("blobs", "arc")
_SPLIT_CODE = {"train": 1, "test": 2}
POOL_SIZE = min(len(pool_indices(pool)) for pool in SPLIT_POOL.values())

#: The one bin of the data-set cell, ARC-sized (0.6 m x 0.4 m inside); its cameras are
#: "tote-0" and "tote-1" (`sim.layout.overhead_cameras`).
BIN = BinSpec("tote", (0.0, 0.0, 0.0), (0.6, 0.4), color=(0.2, 0.25, 0.5, 1.0))
#: Heightmap volume above the floor (metres), as the ARC heightmaps' 0.3 m cap.
HEIGHTMAP_TOP = 0.3


@dataclass(frozen=True)
class DatagenConfig:
    """Per-scene settings of a data set (written into dataset.json)."""

    objects: int = 10  # objects dropped into the bin
    suction_trials: int = 100  # suction attempts per view
    grasp_trials: int = 40  # parallel-jaw attempts per scene, cells drawn uniformly over the objects
    grasp_candidate_trials: int = 0  # more, drawn where the fingers have room (sim.datagen.grasp_trials)
    label_radius_px: int = 2  # a suction verdict is painted on its pixel's disc of this radius (same object)
    seal_label_stride: int = 4  # dense seal-model labels every this many pixels (label-seal/); 0: none
    porous_fraction: float = 0.1
    depth_noise: float = 0.0  # std dev of the rendered depth, metres
    scale_range: tuple[float, float] = (0.6, 1.0)
    camera_width: int = 640
    camera_height: int = 480
    resolution: float = 0.002  # heightmap cell, metres
    grasp_width: float = 0.11  # jaw opening of every grasp trial, metres (fully open)
    object_set: str = "blobs"  # "blobs": random_urdfs pools; "arc": the ARC items (train: known + pool, test: novel)
    camera_noise: bool = False  # the cameras' SR300-like sensor model (sim.sensors), as the cell's

    def __post_init__(self) -> None:
        for name in ("objects", "suction_trials", "grasp_trials", "grasp_candidate_trials", "label_radius_px", "seal_label_stride"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.objects > POOL_SIZE:
            raise ValueError(f"objects must be at most {POOL_SIZE} (the size of an object pool), got {self.objects}")
        if not 0.0 <= self.porous_fraction <= 1.0:
            raise ValueError(f"porous_fraction must be in [0, 1], got {self.porous_fraction}")
        if self.depth_noise < 0:
            raise ValueError(f"depth_noise must be >= 0, got {self.depth_noise}")
        if self.object_set not in OBJECT_SETS:
            raise ValueError(f"object_set must be one of {OBJECT_SETS}, got {self.object_set!r}")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["scale_range"] = list(self.scale_range)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DatagenConfig":
        """The settings `as_dict` wrote (dataset.json); keys it lacks take their defaults."""
        d = dict(d)
        if "scale_range" in d:
            d["scale_range"] = tuple(d["scale_range"])
        return cls(**d)


@dataclass(frozen=True)
class SceneJob:
    """One scene to make: where its files go and everything it depends on."""

    out: str  # the data set's root folder
    split: str
    index: int
    seed: int  # this scene's own seed (scene_seed)
    config: DatagenConfig

    @property
    def scene_id(self) -> str:
        return f"{self.index:06d}"

    @property
    def pool(self) -> str:
        return SPLIT_POOL[self.split]


def scene_seed(base_seed: int, split: str, index: int) -> int:
    """Seed of scene `index` of `split`: a hash of (base seed, split, index), 32 bits."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return int(np.random.SeedSequence([int(base_seed), _SPLIT_CODE[split], int(index)]).generate_state(1)[0])


def scene_jobs(out: str, splits: list[str], scenes: int, base_seed: int, config: DatagenConfig) -> list[SceneJob]:
    """The scenes of a data set, split by split, in index order."""
    return [SceneJob(str(out), split, i, scene_seed(base_seed, split, i), config)
            for split in splits for i in range(int(scenes))]


def layout() -> CellLayout:
    """The data-set cell: one bin, the tool's home beside it, out of its cameras' view."""
    return CellLayout(bins=(BIN,))


@dataclass(frozen=True)
class Grid:
    """The heightmap grid over the bin: row r covers y, column c covers x (as perception.types.Heightmap)."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]
    resolution: float

    @property
    def shape(self) -> tuple[int, int]:
        return (int(round((self.y[1] - self.y[0]) / self.resolution)),
                int(round((self.x[1] - self.x[0]) / self.resolution)))

    def cell_xy(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) of a cell's centre."""
        return (self.x[0] + (col + 0.5) * self.resolution, self.y[0] + (row + 0.5) * self.resolution)

    def as_dict(self) -> dict:
        return {"bounds": {"x": list(self.x), "y": list(self.y), "z": list(self.z)},
                "resolution": self.resolution, "shape": list(self.shape)}


def heightmap_grid(resolution: float) -> Grid:
    """The bin's inner floor area, `HEIGHTMAP_TOP` high: 300 x 200 cells at 2 mm, as ARC's."""
    cx, cy, cz = BIN.center
    sx, sy = BIN.size
    return Grid((cx - sx / 2, cx + sx / 2), (cy - sy / 2, cy + sy / 2), (cz, cz + HEIGHTMAP_TOP), float(resolution))
