"""Training the cross-domain matching networks: every row of the paper's Table 3.

Methods (`METHODS`; docs/recognition-nets.md says why each exists):

* `nn`: nearest neighbour on frozen features: the product-stream teacher on both sides.
  With no `--product-weights` this is also how the teacher is trained and saved.
* `siamese`: one trunk for both domains, trained with the distance-ratio loss.
* `two-stream`: two trunks, both trained.
* `ge`: guided embedding: the product stream is the frozen teacher, the observed one trains.
* `n-net`: GE + the multi-anchor switch (MP).
* `k-net`: N-net + the auxiliary classification over the known identities.
* `two-stage`: K-net and N-net, and the recollection threshold.

The teacher. The paper's product stream is an ImageNet ResNet-50. A lab that has such
weights passes them as a state_dict file (`product_weights`, width 64). Without them,
the teacher is a ResNet trained here to classify the training identities' *product
images* (known ARC items and the generated pool, strongly augmented): it never sees
an observed image, so, frozen, it gives the observed stream a product space that was
shaped by products alone, as ImageNet's was. Every trained stream starts from it.

Balanced pairs: each observed crop in a batch is one anchor with one matching product
image (its item's) and one non-matching (another training identity's), 1:1.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from perception.nets.augment import augment
from perception.nets.matching import MatchingNet, distance_ratio_loss, multi_anchor_positive, normalise
from perception.nets.resnet import ResNet, load_state_dict_file
from perception.recognition_crops import CropSet, Validation, crop_set, validation_split
from perception.recognition_fusion import calibrate, colour_item_distances, fuse
from perception.recognition_model import FORMAT, embed, float_state, load_model_record, pairwise_item_distances
from perception.train_loop import Distributed, Phase, init_distributed, resolve_device, save_model, train_phase

METHODS = ("nn", "siamese", "two-stream", "ge", "n-net", "k-net", "two-stage")
#: (shared, guided, multi-anchor, auxiliary classes) of each trained stream.
STREAMS = {
    "siamese": (True, False, False, False),
    "two-stream": (False, False, False, False),
    "ge": (False, True, False, False),
    "n-net": (False, True, True, False),
    "k-net": (False, True, True, True),
}


@dataclass
class TrainConfig:
    method: str = "two-stage"
    depth: int = 18
    width: int = 16
    image_size: int = 96
    batch: int = 48
    teacher_steps: int = 3000
    steps: int = 3000  # per trained observed stream
    lr: float = 1e-3
    seed: int = 0
    device: str = "cpu"
    product_weights: str | None = None  # a torchvision ResNet state_dict file for the product stream
    teacher: str | None = None  # a model file whose product stream is the teacher (skip training one)
    known_fraction: float = 0.5  # K-net: share of each batch's anchors drawn from the known ARC items
    checkpoint_every: int = 200
    validate_every: int = 250

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("batch", "teacher_steps", "steps", "image_size", "checkpoint_every", "validate_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.known_fraction <= 1.0:
            raise ValueError(f"known_fraction must be in [0, 1], got {self.known_fraction}")
        if self.image_size < 32:
            raise ValueError(f"image_size must be >= 32, got {self.image_size}")
        if self.product_weights and self.teacher:
            raise ValueError("give --product-weights or --teacher, not both")


class _Classifier(nn.Module):
    """The teacher while it trains: a trunk and a linear classifier over the training identities."""

    def __init__(self, trunk: ResNet, classes: int):
        super().__init__()
        self.trunk = trunk
        self.head = nn.Linear(trunk.feature_dim, classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x))


class _Matching(nn.Module):
    """MatchingNet as one forward call (what DistributedDataParallel wraps)."""

    def __init__(self, net: MatchingNet):
        super().__init__()
        self.net = net

    def forward(self, observed: torch.Tensor, product: torch.Tensor | None = None):
        emb = self.net.embed_observed(observed)
        prod = None if product is None else self.net.embed_product(product)
        logits = None if self.net.aux is None else self.net.aux(emb)
        return emb, prod, logits


class Trainer:
    """Trains one method on a recognition data set's train split and writes the model file."""

    def __init__(self, data: str | Path, config: TrainConfig, out: str | Path, checkpoints: str | Path | None = None,
                 resume: bool = False, quiet: bool = False, say: Callable[[str], None] | None = None):
        self.config = config
        self.out = Path(out)
        self.data = Path(data)
        self.checkpoints = Path(checkpoints) if checkpoints else self.out.with_name(self.out.name + ".ckpt")
        self.resume, self.quiet = resume, quiet
        self.device = resolve_device(config.device)
        self.dist: Distributed = init_distributed(self.device)
        self.say = say if say is not None else (lambda line: None)
        self.history: dict[str, list[dict]] = {}
        torch.manual_seed(config.seed)
        self.crops: CropSet = crop_set(data, "train", config.image_size, progress=self._say)
        self.val: Validation = validation_split(self.crops)
        if len(self.val.train_ids) < 2:
            raise ValueError(f"{data}: the train split names {len(self.crops.names)} items; training needs at least 2")
        self.class_of = {int(i): k for k, i in enumerate(self.val.train_ids)}
        self.views_of = [np.intersect1d(np.flatnonzero(self.crops.view_item == i), self.val.train_views)
                         for i in range(len(self.crops.names))]
        self.train_ids = np.asarray([i for i in self.val.train_ids if len(self.views_of[i])], np.int64)
        self._say(f"train: {len(self.crops.names)} identities ({len(self.val.train_ids)} trained on, "
                  f"{len(self.val.novel_ids)} kept out as novel), {len(self.val.train_views)} training views; "
                  f"validation {len(self.val.known_samples)} known + {len(self.val.novel_samples)} novel samples")

    def _say(self, line: str) -> None:
        if self.dist.main and not self.quiet:
            self.say(line)

    # ------------------------------------------------------------------ phases

    def run(self) -> dict:
        c = self.config
        start = time.monotonic()
        teacher = self._teacher()
        nets: dict[str, MatchingNet] = {}
        if c.method == "nn":
            nets["n"] = MatchingNet(c.depth, c.width, shared=True)
            nets["n"].observed.load_state_dict(teacher.state_dict())
        elif c.method == "two-stage":
            nets["k"] = self._stream("k-net", teacher)
            nets["n"] = self._stream("n-net", teacher)
        else:
            nets["n"] = self._stream(c.method, teacher)
        record = self._model_record(nets, time.monotonic() - start) if self.dist.main else None
        save_model(record, self.out, self.dist)
        if record is not None:
            self._say(f"train: wrote {self.out} ({self.out.stat().st_size / 1e6:.1f} MB) in {record['trained']['seconds']:.0f} s")
        return record

    def _teacher(self) -> ResNet:
        c = self.config
        trunk = ResNet(c.depth, c.width)
        if c.product_weights:
            load_state_dict_file(trunk, c.product_weights)
            return trunk.to(self.device).eval()
        if c.teacher:
            record = load_model_record(c.teacher)
            if (record["depth"], record["width"], record["image_size"]) != (c.depth, c.width, c.image_size):
                raise ValueError(f"{c.teacher}: a resnet{record['depth']} of width {record['width']} at "
                                 f"{record['image_size']} px, not the {c.depth}/{c.width}/{c.image_size} asked for")
            net = record["nets"]["n"]
            trunk.load_state_dict(float_state(record["streams"][net["product"]]))
            return trunk.to(self.device).eval()
        model = _Classifier(trunk, len(self.train_ids)).to(self.device)
        products = [torch.from_numpy(p) for p in self.crops.products]
        counts = np.asarray([len(p) for p in products])

        def loss(module, rng, gen):
            ids = rng.choice(self.train_ids, c.batch)
            imgs = torch.stack([products[i][rng.integers(counts[i])] for i in ids])
            x = augment(normalise(imgs.to(self.device)), gen, strength=1.5)
            target = torch.as_tensor([self.class_of[int(i)] for i in ids], device=self.device)
            return nn.functional.cross_entropy(module(x), target)

        def validate(module):
            probe = MatchingNet(c.depth, c.width, shared=True).to(self.device)
            probe.observed.load_state_dict(module.trunk.state_dict())
            return self._validate(probe.eval())

        phase = Phase("teacher", c.teacher_steps, lr=c.lr, checkpoint_every=c.checkpoint_every,
                      validate_every=c.validate_every)
        self.history["teacher"] = (train_phase(model, phase, loss, seed=c.seed, device=self.device,
                                               checkpoint=self.checkpoints / "teacher.pt", resume=self.resume,
                                               distributed=self.dist, validate=validate, quiet=self.quiet))
        return model.trunk.eval()

    def _stream(self, method: str, teacher: ResNet) -> MatchingNet:
        c = self.config
        shared, guided, multi_anchor, aux = STREAMS[method]
        net = MatchingNet(c.depth, c.width, shared=shared, guided=guided,
                          classes=len(self.train_ids) if aux else 0)
        net.observed.load_state_dict(teacher.state_dict())
        if net.product is not None:
            net.product.load_state_dict(teacher.state_dict())
        net = net.to(self.device)
        module = _Matching(net)
        products = [torch.from_numpy(p) for p in self.crops.products]
        counts = torch.as_tensor([len(p) for p in products], device=self.device)
        table = None
        if guided:  # the frozen product stream's embeddings, computed once
            table = _padded(embed(net.product, self.crops.products, self.device))
        n_train = len(self.train_ids)

        # K-net is the specialist of the known items: a share of its anchors comes from the
        # real known items whatever the pool's size; every other stream samples all identities.
        real = np.flatnonzero([self.crops.sources[i] == "arc" for i in self.train_ids])
        n_real = int(round(c.known_fraction * c.batch)) if len(real) and aux else 0

        def loss(runner, rng, gen):
            pick = rng.integers(n_train, size=c.batch)
            if n_real:
                pick[:n_real] = real[rng.integers(len(real), size=n_real)]
            ids = self.train_ids[pick]
            other = self.train_ids[(pick + rng.integers(1, n_train, size=c.batch)) % n_train]
            views = np.asarray([self.views_of[i][rng.integers(len(self.views_of[i]))] for i in ids])
            obs = augment(normalise(torch.from_numpy(self.crops.views[views]).to(self.device)), gen)
            ids_t, other_t = torch.as_tensor(ids, device=self.device), torch.as_tensor(other, device=self.device)
            if guided:
                emb, _, logits = runner(obs)
                if multi_anchor:
                    pos = multi_anchor_positive(emb, table[ids_t], counts[ids_t])
                else:
                    pos = table[ids_t, _random_index(counts[ids_t], gen)]
                neg = table[other_t, _random_index(counts[other_t], gen)]
            else:
                pos_img = torch.stack([products[i][rng.integers(len(products[i]))] for i in ids])
                neg_img = torch.stack([products[i][rng.integers(len(products[i]))] for i in other])
                prod = augment(normalise(torch.cat([pos_img, neg_img]).to(self.device)), gen)
                emb, prod_emb, logits = runner(obs, prod)
                pos, neg = prod_emb[:c.batch], prod_emb[c.batch:]
            out = distance_ratio_loss(emb, pos, neg)
            if logits is not None:
                target = torch.as_tensor([self.class_of[int(i)] for i in ids], device=self.device)
                out = out + nn.functional.cross_entropy(logits, target)
            return out

        phase = Phase(method, c.steps, lr=c.lr * 0.3, checkpoint_every=c.checkpoint_every, validate_every=c.validate_every)
        hist = train_phase(module, phase, loss, seed=c.seed, device=self.device,
                           checkpoint=self.checkpoints / f"{method}.pt", resume=self.resume,
                           distributed=self.dist, validate=lambda m: self._validate(m.net), quiet=self.quiet)
        self.history[method] = hist
        return net.eval()

    # -------------------------------------------------------------- validation

    def _val_distances(self, net: MatchingNet) -> tuple[np.ndarray, np.ndarray]:
        """(samples, identities) distances of every validation sample (known then novel) to every identity."""
        samples = np.concatenate([self.val.known_samples, self.val.novel_samples])
        return pairwise_item_distances(net, self.crops, samples, self.device), samples

    def _validate(self, net: MatchingNet) -> dict:
        return self._figures(*self._val_distances(net))

    def _figures(self, d: np.ndarray, samples: np.ndarray) -> dict:
        """Validation top-1 (percent) from the distances `_val_distances` gives."""
        right = d.argmin(axis=1) == self.crops.sample_item[samples]
        nk = len(self.val.known_samples)
        arc = np.asarray([self.crops.sources[self.crops.sample_item[s]] == "arc" for s in samples[:nk]], bool)
        out = {"val_known": 100.0 * float(right[:nk].mean()) if nk else 0.0,
               "val_novel": 100.0 * float(right[nk:].mean()) if len(right) > nk else 0.0}
        if arc.any():  # the known ARC items alone (the rest of the known are pool products)
            out["val_arc"] = 100.0 * float(right[:nk][arc].mean())
        return out

    def _model_record(self, nets: dict[str, MatchingNet], seconds: float) -> dict:
        c = self.config
        streams: dict[str, dict] = {}
        entries: dict[str, dict] = {}
        validation: dict[str, dict] = {}
        distances = {key: self._val_distances(net) for key, net in nets.items()}
        colour = self._colour_distances(distances["n"][1])
        for key, net in nets.items():
            d, samples = distances[key]
            truth = self.crops.sample_item[samples]
            temp = calibrate(d, truth)  # the net's own, then the colour's beside it
            colour_temp = calibrate(colour, truth, prior=d / temp, allow_none=True)
            obs_name = f"{key}.observed"
            streams[obs_name] = _half(net.observed.state_dict())
            if net.product is None:
                prod_name = obs_name
            else:
                prod_name = "teacher" if net.guided else f"{key}.product"  # K- and N-net share the frozen one
                streams.setdefault(prod_name, _half(net.product.state_dict()))
            entries[key] = {"observed": obs_name, "product": prod_name, "temperature": temp,
                            "colour_temperature": colour_temp}
            validation[key] = self._figures(d, samples)
            if colour_temp is not None:
                validation[key]["with_colour"] = self._figures(fuse(d / temp, colour, colour_temp), samples)
        recollection = None
        if "k" in nets:
            recollection = self._recollection(*distances["k"], entries["k"]["temperature"])
        return {
            "format": FORMAT, "method": c.method, "depth": c.depth, "width": c.width, "image_size": c.image_size,
            "known": [self.crops.names[i] for i in self.val.train_ids],
            "streams": streams, "nets": entries, "recollection": recollection, "validation": validation,
            "trained": {"config": asdict(c), "seconds": round(seconds, 1), "history": self.history,
                        "processes": self.dist.world},
        }

    def _colour_distances(self, samples: np.ndarray) -> np.ndarray:
        """The colour matcher's distances of the validation samples (their full views) to every identity."""
        start = time.monotonic()
        out = colour_item_distances(self.data, "train", samples, self.crops.names)
        self._say(f"train: colour distances of {len(samples)} validation samples in {time.monotonic() - start:.0f} s")
        return out

    def _recollection(self, d: np.ndarray, samples: np.ndarray, temperature: float) -> dict:
        """The threshold on K-net's distance (`d`, from `_val_distances`) to the nearest known
        product that best tells known from novel."""
        known_cols = np.asarray(self.val.train_ids)
        score = d[:, known_cols].min(axis=1) / temperature
        is_known = np.zeros(len(samples), bool)
        is_known[:len(self.val.known_samples)] = True
        threshold, accuracy = choose_threshold(score, is_known)
        return {"threshold": threshold, "validation_accuracy": round(100.0 * accuracy, 1),
                "validation_samples": {"known": int(is_known.sum()), "novel": int((~is_known).sum())}}


def choose_threshold(score: np.ndarray, is_known: np.ndarray) -> tuple[float, float]:
    """(threshold, balanced accuracy): call a sample known when its score <= threshold.

    Candidates are the midpoints between consecutive sorted scores (and one beyond each
    end); the best balanced accuracy (mean of the known and the novel hit rates) wins,
    the smallest such threshold on a tie. Needs samples of both kinds.
    """
    score = np.asarray(score, float)
    is_known = np.asarray(is_known, bool)
    if is_known.all() or not is_known.any():
        raise ValueError("choosing a recollection threshold needs validation samples of known and of novel items")
    s = np.unique(score)
    candidates = np.concatenate([[s[0] - 1.0], (s[:-1] + s[1:]) / 2.0, [s[-1] + 1.0]])
    best_t, best_acc = float(candidates[0]), -1.0
    for t in candidates:
        said = score <= t
        acc = 0.5 * (said[is_known].mean() + (~said[~is_known]).mean())
        if acc > best_acc + 1e-12:
            best_t, best_acc = float(t), float(acc)
    return best_t, best_acc


def _random_index(counts: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    return (torch.rand(len(counts), generator=gen).to(counts.device) * counts).long().clamp_max(counts - 1)


def _padded(per_item: list[torch.Tensor]) -> torch.Tensor:
    k = max(len(t) for t in per_item)
    out = torch.zeros(len(per_item), k, per_item[0].shape[1], device=per_item[0].device)
    for i, t in enumerate(per_item):
        out[i, :len(t)] = t
    return out


def _half(state: dict) -> dict:
    """Float weights in half precision (the file's size); integer buffers as they are."""
    return {k: v.detach().cpu().half() if v.is_floating_point() else v.detach().cpu() for k, v in state.items()}



