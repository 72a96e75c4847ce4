"""Training the affordance FCNs on an affordance data set (`pickfirst sim datagen`).

    pickfirst train affordances --kind suction|grasp --data DIR --out MODEL [--steps N] ...

Grasp: each scene's heightmap with its jaw attempts (`grasp-label/`), each label taken at
its cell (and the cells around it within one) in the rotation nearest its angle, grasp-down
head (the data sets have no flush-grasp attempts yet: that head is not trained). A step
is one heightmap, through at most `batch` of the rotations its labels ask for. Held out:
every tenth scene (at least one), scored by the top-1 precision of its attempts ranked by
the network.

Reads DIR/train only (known objects; DIR/test holds the novel ones and is never read).
Each view's target joins its two label images: the dense seal-model labels
(`label-seal/`) as the base, and the physical attempts (`label/`) over them where they
were made (they also know whether the tool got there and the object stayed on): 1 good,
0 bad, ignored where neither says (the paper: pixels labelled neither carry no loss).
The loss is the two-class cross-entropy, each class weighted by the other's share (good
spots are rarer). One view in ten (every tenth scene) is held out to validate: the
precision of each view's top-1 pixel among the labelled ones. The loop is the one the
recognition networks use (`perception/train_loop.py`: progress, checkpoints, resume,
`--device`, torchrun DDP, deterministic per seed on CPU).

The model file (torch.save of a dict, a few MB at width 16): `format`, `kind`, `config`,
`state_dict`, `history`, `trained` (seconds, steps, views).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from perception.dataset import _read_label, check_split, read_grasp_labels, read_heightmap, read_scene, read_view_sample
from perception.errors import PerceptionInputError
from perception.metrics import LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED
from perception.nets.affordance import GRASP_DOWN_HEAD, GraspFCN, SuctionFCN
from perception.train_loop import Phase, init_distributed, read_model_file, resolve_device, save_model, train_phase

MODEL_FORMAT = "pickfirst-affordance-model/1"
IGNORE = -1
LABELS = ("both", "trials", "seal")
KINDS = ("suction", "grasp")


@dataclass(frozen=True)
class AffordanceTrainConfig:
    kind: str = "suction"
    depth: int = 18
    width: int = 16
    scale: float = 0.5  # the towers at half resolution: 4x less work on a 2-core CPU
    output_stride: int = 8  # the trunks' (32 = the paper's: maps from 1/32 of the towers' input, too coarse here)
    steps: int = 1000
    batch: int = 2  # views per step and process
    lr: float = 1e-3
    labels: str = "both"  # "trials" (label/), "seal" (label-seal/) or "both"
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.labels not in LABELS:
            raise ValueError(f"labels must be one of {', '.join(LABELS)}, got {self.labels!r}")
        for name in ("steps", "batch", "width"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")


def target(label: np.ndarray | None, seal: np.ndarray | None) -> np.ndarray:
    """(H, W) int64 training target: the seal labels, the attempts' over them; IGNORE elsewhere."""
    base = label if label is not None else seal
    if base is None:
        raise ValueError("a view needs a label image or a seal label image")
    out = np.full(base.shape, IGNORE, np.int64)
    for img in (seal, label):  # the attempts last: they win where both say something
        if img is None:
            continue
        out[img == LABEL_GOOD] = 1
        out[img == LABEL_BAD] = 0
    return out


@dataclass
class SuctionViews:
    """Every labelled view of a split, as tensors: colour (N, 3, H, W) uint8 (`rgb(i)` in
    [0, 1]), depth (N, 1, H, W) metres, targets (N, H, W)."""

    names: list[str]
    color: torch.Tensor
    depth: torch.Tensor
    targets: torch.Tensor

    def rgb(self, index) -> torch.Tensor:
        return self.color[index].float().div(255.0)


def load_suction_views(root: str | Path, labels: str = "both", split: str = "train",
                       progress: Callable[[str], None] | None = None) -> SuctionViews:
    folder, scenes = check_split(root, split, heightmaps=False)
    names, colors, depths, targets = [], [], [], []
    for scene in scenes:
        info = read_scene(folder, scene)
        for sample in info.samples:
            s = read_view_sample(folder, sample)
            seal_path = folder / "label-seal" / f"{sample}.png"
            seal = _read_label(seal_path) if labels != "trials" and seal_path.is_file() else None
            if labels == "seal" and seal is None:
                raise PerceptionInputError(f"{seal_path}: no seal label (make the data with --seal-stride > 0)")
            t = target(s.label if labels != "seal" else None, seal)
            names.append(sample)
            colors.append(s.view.color)
            depths.append(s.view.depth)
            targets.append(t)
    if not names:
        raise PerceptionInputError(f"{folder}: no views to train on")
    if progress is not None:
        progress(f"train affordances: {len(names)} views from {len(scenes)} scenes of {folder}")
    return SuctionViews(names, torch.from_numpy(np.stack(colors)).permute(0, 3, 1, 2).contiguous(),
                        torch.from_numpy(np.stack(depths)).unsqueeze(1).float(),
                        torch.from_numpy(np.stack(targets)))


def class_weights(targets: torch.Tensor) -> torch.Tensor:
    """Each class weighted by the other's share of the labelled pixels (capped at 10:1)."""
    good = float((targets == 1).sum())
    bad = float((targets == 0).sum())
    if good == 0 or bad == 0:
        raise PerceptionInputError(f"the labels hold {int(good)} good and {int(bad)} bad pixels: training needs both")
    ratio = min(bad / good, 10.0)
    return torch.tensor([1.0, ratio]) / (1.0 + ratio) * 2.0


def top1_precision(net: SuctionFCN, views: SuctionViews, index: np.ndarray, device: torch.device) -> float:
    """Percent of views whose most afforded labelled pixel is labelled good."""
    hits = 0
    for i in index:
        with torch.no_grad():
            a = net.affordance(views.rgb(slice(i, i + 1)).to(device), views.depth[i:i + 1].to(device))[0, 0].cpu()
        t = views.targets[i]
        labelled = t != IGNORE
        a = torch.where(labelled, a, torch.full_like(a, -1.0))
        hits += int(t.flatten()[int(torch.argmax(a))] == 1)
    return 100.0 * hits / max(len(index), 1)


class AffordanceTrainer:
    def __init__(self, data: str | Path, config: AffordanceTrainConfig, out: str | Path,
                 checkpoints: str | Path | None = None, resume: bool = False, quiet: bool = False,
                 say: Callable[[str], None] | None = None) -> None:
        self.config, self.out = config, Path(out)
        self.checkpoints = Path(checkpoints) if checkpoints else self.out.with_name(self.out.name + ".ckpt")
        self.resume, self.quiet = resume, quiet
        self.device = resolve_device(config.device)
        self.dist = init_distributed(self.device)
        self.say = say if say is not None else (lambda line: None)
        torch.manual_seed(config.seed)
        if config.kind == "suction":
            self.views = load_suction_views(data, config.labels, progress=self._say)
            n = len(self.views.names)
        else:
            self.scenes = load_grasp_scenes(data, progress=self._say)
            n = len(self.scenes)
        self.val_index = np.arange(n)[np.arange(n) % 10 == 9] if n >= 10 else np.arange(n)[-1:]
        self.train_index = np.setdiff1d(np.arange(n), self.val_index) if n > 1 else np.arange(n)
        if config.kind == "suction":
            self.weights = class_weights(self.views.targets[torch.from_numpy(self.train_index)])
        else:
            good = np.concatenate([self.scenes[i].labels[:, 3] for i in self.train_index])
            self.weights = class_weights(torch.from_numpy(good))

    def _say(self, line: str) -> None:
        if self.dist.main and not self.quiet:
            self.say(line)

    def _phase(self, name: str) -> Phase:
        steps = self.config.steps
        every = max(10, min(200, steps // 5))
        return Phase(name, steps, lr=self.config.lr, checkpoint_every=every, validate_every=every,
                     log_every=max(1, min(50, steps // 20)))

    def run(self) -> dict:
        c = self.config
        start = time.monotonic()
        if c.kind == "suction":
            net, history = self._train_suction()
            extra = {"views": len(self.train_index), "validation_views": len(self.val_index)}
        else:
            net, history = self._train_grasp()
            # the data sets hold no flush-grasp attempts yet: only the grasp-down head learns
            extra = {"heightmaps": len(self.train_index), "validation_heightmaps": len(self.val_index),
                     "heads": ["grasp-down"]}
        record = {"format": MODEL_FORMAT, "kind": c.kind, "config": asdict(c),
                  "state_dict": {k: v.cpu() for k, v in net.state_dict().items()}, "history": history,
                  "trained": {"seconds": round(time.monotonic() - start, 1), "steps": c.steps, **extra}}
        save_model(record, self.out, self.dist)
        self._say(f"train affordances: wrote {self.out} ({self.out.stat().st_size / 1e6:.1f} MB) in "
                  f"{record['trained']['seconds']:.0f} s")
        return record

    def _train_suction(self):
        c = self.config
        net = SuctionFCN(c.depth, c.width, c.scale, c.output_stride).to(self.device)
        weights = self.weights.to(self.device)
        views, index = self.views, self.train_index

        def batch_loss(module, rng: np.random.Generator, gen: torch.Generator) -> torch.Tensor:
            pick = rng.choice(index, size=c.batch, replace=len(index) < c.batch)
            color, depth, t = views.rgb(pick), views.depth[pick], views.targets[pick]
            if bool(torch.rand(1, generator=gen) < 0.5):  # a mirrored view is as good a view
                color, depth, t = color.flip(-1), depth.flip(-1), t.flip(-1)
            logits = module(color.to(self.device), depth.to(self.device))[:, 0]  # (B, 2, H, W)
            return F.cross_entropy(logits, t.to(self.device), weight=weights, ignore_index=IGNORE)

        history = train_phase(net, self._phase("suction-fcn"), batch_loss, seed=c.seed, device=self.device,
                              checkpoint=self.checkpoints / "suction-fcn.pt", resume=self.resume,
                              distributed=self.dist, quiet=self.quiet,
                              validate=lambda m: {"val_top1": top1_precision(m, views, self.val_index, self.device)})
        return net, history

    def _train_grasp(self):
        c = self.config
        net = GraspFCN(c.depth, c.width, rotations=16, scale=c.scale, output_stride=c.output_stride).to(self.device)
        weights = self.weights.to(self.device)
        scenes, index = self.scenes, self.train_index
        held = [scenes[i] for i in self.val_index]

        def batch_loss(module, rng: np.random.Generator, gen: torch.Generator) -> torch.Tensor:
            scene = scenes[int(rng.choice(index))]
            present = np.unique(scene.labels[:, 2])
            ks = sorted(int(k) for k in rng.choice(present, size=min(c.batch, len(present)), replace=False))
            fcn = module.module if hasattr(module, "module") else module  # DDP wraps it
            logits = fcn.rotation_logits(scene.rgb().to(self.device), scene.height.to(self.device), ks)
            t = _grasp_targets(scene, ks, tuple(scene.height.shape[2:])).to(self.device)
            return F.cross_entropy(logits[:, GRASP_DOWN_HEAD], t, weight=weights, ignore_index=IGNORE)

        history = train_phase(net, self._phase("grasp-fcn"), batch_loss, seed=c.seed, device=self.device,
                              checkpoint=self.checkpoints / "grasp-fcn.pt", resume=self.resume,
                              distributed=self.dist, quiet=self.quiet,
                              validate=lambda m: {"val_top1": grasp_top1(m, held, self.device)})
        return net, history


@dataclass
class GraspScene:
    """One heightmap and its attempts: colour (1, 3, H, W) uint8, height (1, 1, H, W) m, and
    per attempt (row, col, rotation index, good)."""

    name: str
    color: torch.Tensor
    height: torch.Tensor
    labels: np.ndarray  # (n, 4) int64: row, col, rotation, good (1/0)

    def rgb(self) -> torch.Tensor:
        return self.color.float().div(255.0)


def load_grasp_scenes(root: str | Path, rotations: int = 16, split: str = "train",
                      progress: Callable[[str], None] | None = None) -> list[GraspScene]:
    folder, scenes = check_split(root, split, heightmaps=True)
    step = np.pi / rotations
    out = []
    for scene in scenes:
        info = read_scene(folder, scene)
        hm = read_heightmap(folder, info)
        rows = []
        for g in read_grasp_labels(folder, scene):
            col, row = (int(round(v)) for v in g.pixel)
            if 0 <= row < info.shape[0] and 0 <= col < info.shape[1]:
                rows.append((row, col, int(round((g.angle % np.pi) / step)) % rotations, int(g.good)))
        if not rows:
            continue
        out.append(GraspScene(scene, torch.from_numpy(np.ascontiguousarray(hm.color)).permute(2, 0, 1)[None],
                              torch.from_numpy(np.ascontiguousarray(hm.height)).float()[None, None],
                              np.asarray(rows, np.int64)))
    if not out:
        raise PerceptionInputError(f"{folder}: no scene with grasp attempts to train on")
    if progress is not None:
        progress(f"train affordances: {len(out)} heightmaps, {sum(len(s.labels) for s in out)} grasp attempts "
                 f"from {folder}")
    return out


def _grasp_targets(scene: GraspScene, ks: list[int], shape: tuple[int, int]) -> torch.Tensor:
    """(len(ks), H, W) targets: each attempt's verdict on its cell and the 8 around it, in its rotation."""
    t = torch.full((len(ks), *shape), IGNORE, dtype=torch.long)
    slot = {k: i for i, k in enumerate(ks)}
    for row, col, k, good in scene.labels:
        if int(k) in slot:
            t[slot[int(k)], max(0, row - 1):row + 2, max(0, col - 1):col + 2] = int(good)
    return t


def grasp_top1(net: GraspFCN, scenes: list[GraspScene], device: torch.device) -> float:
    """Percent of scenes whose attempt the network ranks first was good."""
    hits = 0
    for s in scenes:
        with torch.no_grad():
            maps = net(s.rgb().to(device), s.height.to(device))[:, GRASP_DOWN_HEAD].cpu()
        scores = [float(maps[k, row, col]) for row, col, k, _ in s.labels]
        hits += int(s.labels[int(np.argmax(scores)), 3] == 1)
    return 100.0 * hits / max(len(scenes), 1)


def load_affordance_model(path: str | Path) -> SuctionFCN | GraspFCN:
    """The network of a model file `pickfirst train affordances` wrote, in eval mode."""
    return read_affordance_model(path)[0]


def read_affordance_model(path: str | Path) -> tuple[SuctionFCN | GraspFCN, dict]:
    """(network in eval mode, the file's record less its weights)."""
    path = Path(path)
    record = read_model_file(path, "model")
    if not isinstance(record, dict) or record.get("format") != MODEL_FORMAT or record.get("kind") not in KINDS:
        raise ValueError(f"{path}: not an affordance model ({MODEL_FORMAT})")
    c = record["config"]
    stride = int(c.get("output_stride", 32))  # files from before the setting: the paper's 32
    if record["kind"] == "suction":
        net: SuctionFCN | GraspFCN = SuctionFCN(int(c["depth"]), int(c["width"]), float(c["scale"]), stride)
    else:
        net = GraspFCN(int(c["depth"]), int(c["width"]), rotations=16, scale=float(c["scale"]), output_stride=stride)
    net.load_state_dict(record["state_dict"])
    return net.eval(), {k: v for k, v in record.items() if k != "state_dict"}


def load_suction_model(path: str | Path) -> SuctionFCN:
    net = load_affordance_model(path)
    if not isinstance(net, SuctionFCN):
        raise ValueError(f"{path}: not a suction affordance model (a {type(net).__name__})")
    return net
