"""Trained affordance networks as the cell uses them: the maps the proposals come from.

The tree asks for the same maps whichever method makes them (`perception.suction`
`SuctionMap`, `perception.grasp` `GraspMap`), so `suction_proposals`, the seal check,
`grasp_proposals` and the flush sweep check run unchanged behind a network:

- **Suction** (`SuctionNet.maps`): every view of a capture in one batched forward pass
  of the `SuctionFCN`; the map's world points, normals and valid pixels (foreground,
  depth, a normal) are the geometry's, its affordance the network's.
- **Grasps** (`GraspNet.rescore`): the 16 rotations of the `GraspFCN` in one batch over
  the heightmap; the network scores the grasps the geometry can make (a width that fits
  the jaws, the fingers' footprint free: `perception.grasp.grasp_affordance`), grasp
  down from its grasp-down head, flush from its flush head once that is trained (until
  then flush grasps keep the geometry's score). The network has no opening
  width to give, and a grasp the jaws cannot close on is no grasp however good it
  looks. The FCN's 16 rotations are half a turn in 11.25-degree steps; the geometry's
  rotation r (22.5 degrees, a full turn) is the FCN's 2r mod 16.

Model files are those `pickfirst train affordances` writes (`load_affordance_model`).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from perception.affordance_training import load_affordance_model, read_affordance_model
from perception.grasp import GraspMap
from perception.train_loop import resolve_device
from perception.nets.affordance import FLUSH_GRASP_HEAD, GRASP_DOWN_HEAD, GraspFCN, SuctionFCN
from perception.suction import SuctionMap, suction_geometry
from perception.types import CameraView, Heightmap


class SuctionNet:
    """A trained suction FCN, on `device`."""

    def __init__(self, net: SuctionFCN, device: str = "cpu", source: str = "") -> None:
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.source = source

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> "SuctionNet":
        net = load_affordance_model(path)
        if not isinstance(net, SuctionFCN):
            raise ValueError(f"{path}: a grasp model, not a suction one")
        return cls(net, device, str(path))

    def affordances(self, views: Sequence[CameraView]) -> list[np.ndarray]:
        """(H, W) float32 suction affordance per view: one forward pass for all views of a size."""
        out: list[np.ndarray | None] = [None] * len(views)
        by_shape: dict[tuple[int, int], list[int]] = {}
        for i, v in enumerate(views):
            by_shape.setdefault(v.depth.shape, []).append(i)
        for idx in by_shape.values():
            color = torch.from_numpy(np.stack([views[i].color for i in idx])).permute(0, 3, 1, 2).float().div(255.0)
            depth = torch.from_numpy(np.stack([views[i].depth for i in idx]).astype(np.float32))[:, None]
            with torch.no_grad():
                maps = self.net.affordance(color.to(self.device), depth.to(self.device))[:, 0].cpu().numpy()
            for k, i in enumerate(idx):
                out[i] = maps[k].astype(np.float32)
        return out  # type: ignore[return-value]

    def maps(self, views: Sequence[CameraView], foregrounds: Sequence[np.ndarray | None]) -> list[SuctionMap]:
        """A SuctionMap per view: the geometry's points, normals and valid pixels, the network's affordance."""
        nets = self.affordances(views)
        out = []
        for view, fg, aff in zip(views, foregrounds, nets):
            geometry = suction_geometry(view, foreground=fg)  # no baseline scores computed for nothing
            out.append(dataclasses.replace(geometry, affordance=np.where(geometry.valid, aff, 0.0).astype(np.float32)))
        return out


class GraspNet:
    """A trained grasp FCN, on `device`. `flush_head`: whether its flush head was trained
    (the model file says; the data sets hold no flush attempts yet): if not, flush grasps
    keep the geometry's score rather than an untrained head's."""

    def __init__(self, net: GraspFCN, device: str = "cpu", source: str = "", flush_head: bool = False) -> None:
        if net.rotations != 16:
            raise ValueError(f"a grasp FCN of {net.rotations} rotations: the cell's grasps need 16")
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.source, self.flush_head = source, bool(flush_head)

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> "GraspNet":
        net, record = read_affordance_model(path)
        if not isinstance(net, GraspFCN):
            raise ValueError(f"{path}: a suction model, not a grasp one")
        heads = record.get("trained", {}).get("heads", ["grasp-down"])
        return cls(net, device, str(path), flush_head="flush" in heads)

    def affordances(self, heightmap: Heightmap) -> np.ndarray:
        """(16, 2, R, C) float32: the FCN's grasp-down and flush heads at its 16 rotations."""
        color = torch.from_numpy(np.ascontiguousarray(heightmap.color)).permute(2, 0, 1)[None].float().div(255.0)
        height = torch.from_numpy(np.ascontiguousarray(heightmap.height, dtype=np.float32))[None, None]
        with torch.no_grad():
            return self.net(color.to(self.device), height.to(self.device)).cpu().numpy().astype(np.float32)

    def rescore(self, geometry: GraspMap) -> GraspMap:
        """The geometry's grasp map with each feasible grasp scored by the network instead."""
        fcn = self.affordances(geometry.heightmap)
        k = (2 * np.arange(geometry.confidence.shape[0])) % fcn.shape[0]  # the geometry's rotations, in the FCN's
        down = np.where(geometry.confidence > 0, fcn[k, GRASP_DOWN_HEAD], 0.0).astype(np.float32)
        flush = geometry.flush_confidence
        if self.flush_head:
            flush = np.where(flush > 0, fcn[k, FLUSH_GRASP_HEAD], 0.0).astype(np.float32)
        return dataclasses.replace(geometry, confidence=down, flush_confidence=flush)
