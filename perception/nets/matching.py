"""The paper's cross-domain matching networks and their losses.

An *observed* stream embeds crops of the held object; a *product* stream embeds
catalog images; an object is recognised by the product image nearest its embedding
(Euclidean distance between the pooled ResNet features, normalised to length
`EMBED_SCALE`), so a novel item needs only its product images. The variants of the paper's Table 3 are settings of one class:

* `shared=True`: a Siamese network (one trunk for both domains);
* otherwise two streams without weight sharing;
* `guided=True` (GE): the product stream is frozen (ImageNet in the paper; here the
  substitute teacher, see docs/recognition-nets.md) and only the observed stream
  learns to embed into its feature space, which cannot collapse;
* `classes > 0`: K-net's auxiliary classifier over the known items (three fully
  connected layers on the observed features, unused at test time).

The multi-anchor switch (MP) is a loss-side choice: `multi_anchor_positive`.
"""
from __future__ import annotations

import torch
from torch import nn

from perception.nets.resnet import ResNet

#: ImageNet's channel statistics (inputs are normalised as torchvision's weights expect).
MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


#: Embeddings are the pooled features scaled to this length. Raw pooled features are
#: ~30 long and ~30 apart, so the distance-ratio loss saturates at once (e^-10 is 0) and
#: stops teaching; on a sphere of radius 2 a perfectly separated pair still gives a
#: gradient (docs/recognition-nets.md).
EMBED_SCALE = 2.0


def to_embedding(features: torch.Tensor) -> torch.Tensor:
    """Pooled trunk features (N, D) -> embeddings: L2-normalised, times EMBED_SCALE."""
    return torch.nn.functional.normalize(features, dim=1) * EMBED_SCALE


def normalise(images: torch.Tensor) -> torch.Tensor:
    """(N, H, W, 3) uint8 RGB -> (N, 3, H, W) float, ImageNet-normalised."""
    x = images.permute(0, 3, 1, 2).float().div_(255.0)
    mean = torch.tensor(MEAN, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(STD, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


class MatchingNet(nn.Module):
    """Observed and product streams (and K-net's auxiliary head)."""

    def __init__(self, depth: int = 18, width: int = 16, shared: bool = False, guided: bool = False,
                 classes: int = 0):
        super().__init__()
        if shared and guided:
            raise ValueError("a Siamese network cannot have a frozen product stream (guided) and train its observed one")
        self.shared, self.guided = shared, guided
        self.observed = ResNet(depth, width)
        self.product = None if shared else ResNet(depth, width)
        dim = self.observed.feature_dim
        self.aux = None
        if classes > 0:
            self.aux = nn.Sequential(nn.Linear(dim, 512), nn.ReLU(inplace=True), nn.Linear(512, 512),
                                     nn.ReLU(inplace=True), nn.Linear(512, classes))
        if guided:
            for prm in self.product.parameters():
                prm.requires_grad_(False)

    @property
    def product_stream(self) -> ResNet:
        return self.observed if self.product is None else self.product

    def embed_observed(self, x: torch.Tensor) -> torch.Tensor:
        return to_embedding(self.observed(x))

    def embed_product(self, x: torch.Tensor) -> torch.Tensor:
        return to_embedding(self.product_stream(x))

    def train(self, mode: bool = True) -> "MatchingNet":
        super().train(mode)
        if self.guided:  # a frozen stream keeps its batch-norm statistics too
            self.product.eval()
        return self


def distance_ratio_loss(anchor: torch.Tensor, positive: torch.Tensor, negative: torch.Tensor) -> torch.Tensor:
    """The distance-ratio loss (Hoffer and Ailon 2015), as the paper uses it.

    d+ = e^|a - p| / (e^|a - p| + e^|a - n|), d- = e^|a - n| / (same); the loss is
    |(d+, d- - 1)|^2 = d+^2 + (d- - 1)^2, averaged over the batch: 0 when the
    matching pair is much nearer than the non-matching one, 0.5 when they are equal.
    """
    dp = torch.linalg.vector_norm(anchor - positive, dim=1)
    dn = torch.linalg.vector_norm(anchor - negative, dim=1)
    ratio = torch.softmax(torch.stack([dp, dn], dim=1), dim=1)  # (e^dp, e^dn) / sum, stable
    return (ratio[:, 0] ** 2 + (ratio[:, 1] - 1.0) ** 2).mean()


def multi_anchor_positive(anchor: torch.Tensor, item_products: torch.Tensor, counts: torch.Tensor) -> torch.Tensor:
    """The multi-anchor switch: for each anchor, the nearest of its item's product embeddings.

    anchor (B, D); item_products (B, K, D), each row's item's product embeddings padded
    to K; counts (B,) how many of the K are real. The choice carries no gradient (the
    chosen embedding does): an object seen from the side is pulled to the product
    image that shows that side, not to an average of all of them.
    """
    d = torch.linalg.vector_norm(item_products - anchor[:, None, :], dim=2)
    pad = torch.arange(item_products.shape[1], device=anchor.device)[None, :] >= counts[:, None]
    d = d.masked_fill(pad, float("inf"))
    best = d.detach().argmin(dim=1)
    return item_products[torch.arange(len(anchor), device=anchor.device), best]
