"""One training loop for pickfirst's networks: progress, checkpoints, resume, DDP.

A phase (the teacher, an observed stream) is `steps` optimiser steps of a loss that
a `batch_loss(module, rng)` callable computes. The loop:

* draws every random number from generators it owns (numpy for what to sample,
  torch for augmentation), seeded by (seed, phase, rank), so a run is deterministic
  per seed on CPU and a resumed run continues exactly where the interrupted one was;
* writes a checkpoint (module, optimiser, step, generators, history) every
  `checkpoint_every` steps and at the end, atomically; `resume=True` continues from
  it, and a finished phase is not trained again;
* shows a progress bar on stderr (a line per `log_every` steps when stderr is not a
  terminal) with the loss and, every `validate_every` steps, the validation figure;
* under `torchrun` (WORLD_SIZE > 1) wraps the module in DistributedDataParallel
  (gloo on CPU, nccl on CUDA): each rank draws its own batches, gradients are averaged,
  rank 0 alone validates, prints and writes.
"""
from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from perception.errors import PerceptionInputError


@dataclass(frozen=True)
class Distributed:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: torch.device) -> Distributed:
    """Join the torchrun process group when launched by torchrun; else a single process."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Distributed()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return Distributed(dist.get_rank(), dist.get_world_size())


def resolve_device(name: str) -> torch.device:
    """`cpu`, `cuda` or `cuda:N`; a clear error when CUDA is asked for and absent."""
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ValueError(f"device must be cpu or cuda[:N], got {name!r}")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: torch sees no CUDA device on this machine (use --device cpu)")
    if name == "cuda" and int(os.environ.get("WORLD_SIZE", "1")) > 1:
        name = f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    return torch.device(name)


@dataclass
class Phase:
    """One thing to train, and how."""

    name: str
    steps: int
    lr: float = 1e-3
    weight_decay: float = 1e-4
    checkpoint_every: int = 200
    validate_every: int = 200
    log_every: int = 50
    history: list[dict] = field(default_factory=list)


class Progress:
    """A progress bar on stderr: a redrawn line on a terminal, a line every `every` steps elsewhere."""

    def __init__(self, name: str, total: int, every: int, enabled: bool = True, stream=None):
        self.name, self.total, self.every, self.enabled = name, total, every, enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self.first: int | None = None

    def update(self, step: int, loss: float, extra: str = "") -> None:
        if not self.enabled:
            return
        if self.first is None:
            self.first = step - 1
        if not self.tty and step % self.every and step != self.total and not extra:
            return
        done = step / self.total
        rate = (step - self.first) / max(time.monotonic() - self.start, 1e-6)
        eta = (self.total - step) / rate if rate > 0 else math.inf
        bar = "#" * int(24 * done) + "-" * (24 - int(24 * done))
        line = (f"{self.name} [{bar}] {step}/{self.total} loss {loss:.4f}{extra} "
                f"{rate:.1f} step/s eta {_duration(eta)}")
        if self.tty:
            self.stream.write("\r" + line.ljust(110) + ("\n" if step == self.total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    return f"{int(s // 60)}m{int(s % 60):02d}s" if s >= 60 else f"{s:.0f}s"


def train_phase(module: nn.Module, phase: Phase, batch_loss: Callable[[nn.Module, np.random.Generator, torch.Generator], torch.Tensor],
                *, seed: int, device: torch.device, checkpoint: Path, resume: bool, distributed: Distributed,
                validate: Callable[[nn.Module], dict] | None = None, quiet: bool = False) -> list[dict]:
    """Train `module` (already on `device`) for the phase; returns its validation history."""
    params = [p for p in module.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=phase.lr, weight_decay=phase.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(phase.steps, 1), eta_min=phase.lr * 0.05)
    rng = np.random.default_rng([seed, _phase_id(phase.name), distributed.rank])
    gen = torch.Generator(device="cpu").manual_seed(int(rng.integers(2 ** 62)))
    step = 0
    if resume and checkpoint.exists():
        state = torch.load(checkpoint, map_location=device, weights_only=False)
        if state.get("phase") != phase.name or state.get("steps") != phase.steps:
            raise ValueError(f"{checkpoint}: a checkpoint of {state.get('phase')!r} with {state.get('steps')} steps, "
                             f"not of {phase.name!r} with {phase.steps} (delete it or use the same settings)")
        module.load_state_dict(state["module"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        rng.bit_generator.state = state["numpy_rng"][distributed.rank]
        gen.set_state(state["torch_rng"][distributed.rank])
        step = int(state["step"])
        phase.history = list(state.get("history", []))
    runner: nn.Module = module
    if distributed.world > 1:
        runner = nn.parallel.DistributedDataParallel(
            module, device_ids=[device.index] if device.type == "cuda" else None)
    bar = Progress(phase.name, phase.steps, phase.log_every, enabled=distributed.main and not quiet)
    while step < phase.steps:
        module.train()
        opt.zero_grad(set_to_none=True)
        loss = batch_loss(runner, rng, gen)
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        value = float(loss.detach())
        extra = ""
        if validate is not None and distributed.main and (step % phase.validate_every == 0 or step == phase.steps):
            module.eval()
            with torch.no_grad():
                figures = validate(module)
            phase.history.append({"step": step, "loss": value, **figures})
            extra = "".join(f" {k} {v:.1f}" for k, v in figures.items())
        bar.update(step, value, extra)
        if step % phase.checkpoint_every == 0 or step == phase.steps:
            _save_checkpoint(checkpoint, module, opt, sched, phase, step, rng, gen, distributed)
    module.eval()
    return phase.history


def read_model_file(path: str | Path, what: str) -> Any:
    """What a model file (`save_model`) holds; PerceptionInputError naming the file and `what`
    it should be ("recognition model", "model") when it is missing or no torch file."""
    path = Path(path)
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise PerceptionInputError(f"{path}: no such {what} file") from None
    except Exception as exc:
        raise PerceptionInputError(f"{path}: not a {what} file ({exc})") from exc


def save_model(record: dict, out: Path, distributed: Distributed) -> None:
    """Rank 0 writes a finished model's `record` to `out` atomically (a .tmp renamed over it);
    under DDP every rank waits until it is there."""
    if distributed.main:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(out.suffix + ".tmp")
        torch.save(record, tmp)
        tmp.replace(out)
    if distributed.world > 1:
        dist.barrier()


def _phase_id(name: str) -> int:
    return sum((k + 1) * ord(c) for k, c in enumerate(name))


def _save_checkpoint(path: Path, module, opt, sched, phase: Phase, step: int, rng, gen, distributed: Distributed) -> None:
    """Every rank's generators go into rank 0's file so that a resume restores them all."""
    np_state, torch_state = [rng.bit_generator.state], [gen.get_state()]
    if distributed.world > 1:
        np_all: list = [None] * distributed.world
        t_all: list = [None] * distributed.world
        dist.all_gather_object(np_all, np_state[0])
        dist.all_gather_object(t_all, torch_state[0])
        np_state, torch_state = np_all, t_all
    if not distributed.main:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"phase": phase.name, "steps": phase.steps, "step": step, "module": module.state_dict(),
                "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "numpy_rng": np_state,
                "torch_rng": torch_state, "history": phase.history}, tmp)
    tmp.replace(path)
