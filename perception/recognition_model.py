"""A trained recognition model: its file, its product-feature index, its answers.

A model file (`torch.save` of a dict, format `pickfirst.recognition-model/1`) holds the
streams' weights in half precision, which nets use them (`"n"`: the N-net or the
single network of a method; `"k"`: the K-net of the two-stage recognizer), each net's
distance temperature, the known identities it was trained on, and for the two-stage
recognizer the recollection threshold chosen on validation data.

`LearnedRecognizer` is what the tree and the benchmark use:

* `index(items)` embeds every product image of a catalog once (a product image that
  cannot be read or shows no product is skipped with a warning; an item with none
  left is left out, also with a warning); with a cache folder, the features are
  stored under a hash of the model and the catalog's images and read back next time;
* `answer(crops)` gives, for the crops of one held object (several cameras), the
  calibrated distance to every indexed item (the smallest over views and product
  images, divided by the net's temperature, so `identify(..., visual_temperature=1)`
  reads them as log-likelihoods), the visual answer and whether it was called known;
* `view_distances(views, tcp, distances)`: the tree's entry point, as the colour
  matcher's `ProductIndex.view_distances`.

A net may carry a colour temperature (chosen on validation data when it was trained,
`perception.recognition_fusion`); its answers then add the colour matcher's distances
of the same presentation divided by it (`view_distances` computes them; `answer` takes
them), and `fuses_colour` says so. Files written before that carry none: nets alone.

Two stages: the recollection stage calls the object known when K-net's distance to
the nearest known item is at most the threshold; K-net then answers among the known
items, else N-net among the novel ones. The other group stays in the distances with
`GROUP_PENALTY` added (in units of the temperature), so the scale's weight can still
overrule a wrong recollection; the visual answer never leaves the chosen group.
"""
from __future__ import annotations

import hashlib
import io
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from perception.errors import PerceptionInputError
from perception.nets.matching import MatchingNet, normalise, to_embedding
from perception.nets.resnet import ResNet
from perception.object_crops import held_crops, product_crop
from perception.recognition import ProductIndex, held_view_distances
from perception.recognition_fusion import fuse
from perception.train_loop import read_model_file
from perception.types import CameraView

log = logging.getLogger(__name__)
FORMAT = "pickfirst.recognition-model/1"
GROUP_PENALTY = 3.0
EMBED_BATCH = 128


def load_model_record(path: str | Path) -> dict:
    """The dict a model file holds, checked; PerceptionInputError naming the file otherwise."""
    path = Path(path)
    record = read_model_file(path, "recognition model")
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        got = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise PerceptionInputError(f"{path}: format {got!r}, expected {FORMAT!r}")
    return record


def embed(trunk: torch.nn.Module, groups: Sequence[np.ndarray], device: torch.device) -> list[torch.Tensor]:
    """Embeddings (`to_embedding` of the trunk's features) of groups of (K, S, S, 3)
    uint8 crops, one (K, D) tensor per group."""
    sizes = [len(g) for g in groups]
    flat = np.concatenate(groups) if groups else np.zeros((0, 1, 1, 3), np.uint8)
    out = []
    was_training = trunk.training
    trunk.eval()
    with torch.no_grad():
        for a in range(0, len(flat), EMBED_BATCH):
            out.append(to_embedding(trunk(normalise(torch.from_numpy(flat[a:a + EMBED_BATCH]).to(device)))))
    trunk.train(was_training)
    allv = torch.cat(out) if out else torch.zeros(0, getattr(trunk, "feature_dim", 1), device=device)
    return list(torch.split(allv, sizes))


def pairwise_item_distances(net: MatchingNet, crops, samples: np.ndarray, device: torch.device) -> np.ndarray:
    """(len(samples), identities): the smallest distance over a sample's views and an
    identity's product images (`crops`: a recognition_crops.CropSet)."""
    prods = embed(net.product_stream, crops.products, device)
    item_of = torch.cat([torch.full((len(p),), i, device=device) for i, p in enumerate(prods)])
    prod = torch.cat(prods)
    out = np.full((len(samples), len(crops.names)), np.inf)
    want = np.isin(crops.view_sample, samples)
    idx = np.flatnonzero(want)
    if len(idx) == 0:
        return out
    (obs,) = embed(net.observed, [crops.views[idx]], device)
    per_view = _min_per_item(torch.cdist(obs, prod), item_of, len(crops.names)).cpu().numpy()
    row = {int(s): k for k, s in enumerate(samples)}
    for v, s in zip(per_view, crops.view_sample[idx]):
        r = row[int(s)]
        out[r] = np.minimum(out[r], v)
    return out


def _min_per_item(d: torch.Tensor, item_of: torch.Tensor, n_items: int) -> torch.Tensor:
    """(V, P) distances to product images -> (V, n_items), the smallest per item."""
    out = torch.full((d.shape[0], n_items), float("inf"), device=d.device)
    return out.scatter_reduce(1, item_of.long().expand(d.shape[0], -1), d, reduce="amin")


def float_state(state: dict) -> dict:
    """A state_dict stored in half precision, back in float32 (integer buffers as they are)."""
    return {k: v.float() if v.is_floating_point() else v for k, v in state.items()}


@dataclass
class Answer:
    distances: dict[str, float]  # calibrated, every indexed item
    name: str | None  # the visual answer
    known: bool | None  # what the recollection stage (or the answer's own flag) says
    views: int


class LearnedRecognizer:
    """A trained model, bound to a device and (after `index`) to a catalog."""

    temperature = 1.0  # distances are divided by each net's own temperature

    def __init__(self, record: dict, device: str = "cpu", source: str = "<memory>"):
        self.source = source
        self.method = record["method"]
        self.image_size = int(record["image_size"])
        self.known_names = set(record["known"])
        self.recollection = record.get("recollection")
        self.device = torch.device(device)
        self._nets: dict[str, tuple[ResNet, ResNet, float]] = {}
        trunks: dict[str, ResNet] = {}
        for name, state in record["streams"].items():
            trunk = ResNet(int(record["depth"]), int(record["width"]))
            trunk.load_state_dict(float_state(state))
            trunks[name] = trunk.to(self.device).eval()
        for key, net in record["nets"].items():
            self._nets[key] = (trunks[net["observed"]], trunks[net["product"]], float(net["temperature"]))
        # Files written before the colour fusion carry no colour temperature: nets alone.
        self._colour_t = {key: net.get("colour_temperature") for key, net in record["nets"].items()}
        self._colour: ProductIndex | None = None
        buf = io.BytesIO()
        torch.save({k: v for k, v in record.items() if k != "trained"}, buf)
        self.digest = hashlib.sha1(buf.getvalue()).hexdigest()
        self._names: list[str] = []
        self._products: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> "LearnedRecognizer":
        return cls(load_model_record(path), device, str(path))

    @property
    def two_stage(self) -> bool:
        return "k" in self._nets

    @property
    def names(self) -> list[str]:
        return list(self._names)

    @property
    def fuses_colour(self) -> bool:
        """Whether answers add the colour matcher's distances (the model file chose a colour temperature)."""
        return any(t is not None for t in self._colour_t.values())

    # ----------------------------------------------------------------- catalog

    def index(self, items: Sequence[tuple[str, Sequence[np.ndarray]]], cache_dir: str | Path | None = None) -> list[str]:
        """Embed the catalog's product images; returns the names left out (with a warning each)."""
        crops: dict[str, np.ndarray] = {}
        left_out = []
        h = hashlib.sha1(self.digest.encode())
        for name, images in items:
            good = []
            for k, img in enumerate(images):
                try:
                    c = product_crop(img, self.image_size)
                except (PerceptionInputError, ValueError, TypeError) as exc:
                    log.warning("catalog item %s: product image %d unusable (%s); skipped", name, k, exc)
                    continue
                if c is None:
                    log.warning("catalog item %s: product image %d shows no product on its backdrop; skipped", name, k)
                    continue
                good.append(c)
            if not good:
                log.warning("catalog item %s: no usable product image; left out of recognition", name)
                left_out.append(name)
                continue
            crops[name] = np.stack(good)
            h.update(name.encode())
            h.update(crops[name].tobytes())
        if not crops:
            raise PerceptionInputError("catalog: no item has a usable product image")
        self._names = sorted(crops)
        cached = self._read_cache(cache_dir, h.hexdigest())
        if cached is None:
            cached = {}
            for key, (_, product, _) in self._nets.items():
                emb = embed(product, [crops[n] for n in self._names], self.device)
                cached[key] = torch.cat(emb).cpu().numpy()
            cached["item_of"] = np.concatenate([np.full(len(crops[n]), i) for i, n in enumerate(self._names)])
            self._write_cache(cache_dir, h.hexdigest(), cached)
        item_of = torch.as_tensor(cached["item_of"], device=self.device)
        self._products = {k: (torch.as_tensor(cached[k], device=self.device), item_of) for k in self._nets}
        if self.fuses_colour:
            self._colour = ProductIndex([(n, imgs) for n, imgs in items if n in crops], skip_unusable=True)
        return left_out

    @staticmethod
    def _read_cache(cache_dir, key: str) -> dict | None:
        if cache_dir is None:
            return None
        path = Path(cache_dir) / f"{key}.npz"
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None

    @staticmethod
    def _write_cache(cache_dir, key: str, arrays: dict) -> None:
        if cache_dir is None:
            return
        path = Path(cache_dir) / f"{key}.npz"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            buf = io.BytesIO()
            np.savez(buf, **arrays)
            tmp = path.with_suffix(".tmp")
            tmp.write_bytes(buf.getvalue())
            tmp.replace(path)
        except OSError as exc:  # a read-only cache costs time, never the run
            log.warning("recognition feature cache %s not written: %s", path, exc)

    # ----------------------------------------------------------------- answers

    def _distances(self, key: str, crops: list[np.ndarray]) -> np.ndarray:
        observed, _, temperature = self._nets[key]
        (obs,) = embed(observed, [np.stack(crops)], self.device)
        prod, item_of = self._products[key]
        d = _min_per_item(torch.cdist(obs, prod), item_of, len(self._names)).min(dim=0).values
        return d.cpu().numpy() / temperature

    def _with_colour(self, key: str, d: np.ndarray, colour: np.ndarray | None) -> np.ndarray:
        return d if colour is None else fuse(d, colour, self._colour_t[key])

    def answer(self, crops: list[np.ndarray], colour: Mapping[str, float] | None = None) -> Answer:
        """What the crops of one held object (one per camera that saw it) are; `colour`:
        the colour matcher's distances of the same presentation, fused where the model
        file chose a colour temperature (`perception.recognition_fusion`; the recollection
        stage reads K-net's own distance)."""
        if not self._names:
            raise PerceptionInputError("recognizer: index a catalog first (LearnedRecognizer.index)")
        if not crops:
            return Answer({}, None, None, 0)
        names = self._names
        c = None if colour is None else np.array([colour.get(n, np.inf) for n in names])
        known = np.array([n in self.known_names for n in names])
        if not self.two_stage or known.all() or not known.any():
            key = "k" if self.two_stage and known.all() else "n"
            d = self._with_colour(key, self._distances(key, crops), c)
            best = int(np.argmin(d))
            return Answer(dict(zip(names, map(float, d))), names[best], bool(known[best]), len(crops))
        d_k, d_n = self._distances("k", crops), self._distances("n", crops)
        said_known = bool(d_k[known].min() <= float(self.recollection["threshold"]))
        d_k, d_n = self._with_colour("k", d_k, c), self._with_colour("n", d_n, c)
        group = known if said_known else ~known
        chosen, other = (d_k, d_n) if said_known else (d_n, d_k)
        d = np.where(group, chosen, other + GROUP_PENALTY)
        best = int(np.flatnonzero(group)[np.argmin(chosen[group])])
        return Answer(dict(zip(names, map(float, d))), names[best], said_known, len(crops))

    def view_distances(self, views: Sequence[CameraView], tcp_world: np.ndarray, distances: dict[str, float]) -> int:
        """Merge this presentation's distances into `distances` (the smallest per item);
        returns how many views showed the object."""
        crops = held_crops(views, tcp_world, self.image_size)
        if not crops:
            return 0
        colour = None
        if self._colour is not None:
            colour = {}
            held_view_distances(self._colour, views, tcp_world, colour)
        for name, d in self.answer(crops, colour).distances.items():
            distances[name] = min(d, distances.get(name, np.inf))
        return len(crops)
