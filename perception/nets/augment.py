"""Augmentation of object crops on the fly, in torch (batched, on the training device).

What the cameras change and the identity does not: the object's turn in the image
(any angle, either side up), its size in the crop, the light's brightness, contrast
and colour balance, sensor noise. The background outside the object is the crops'
neutral grey (`perception.object_crops.GREY`) before and after.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from perception.nets.matching import MEAN, STD


def augment(x: torch.Tensor, gen: torch.Generator, strength: float = 1.0) -> torch.Tensor:
    """x: (N, 3, H, W) normalised crops -> augmented copies (same shape)."""
    n = x.shape[0]
    dev = x.device
    rnd = lambda *shape: torch.rand(*shape, generator=gen).to(dev)  # noqa: E731
    grey = ((128 / 255.0 - torch.tensor(MEAN, device=dev)) / torch.tensor(STD, device=dev)).view(1, 3, 1, 1)
    angle = rnd(n) * 2 * math.pi
    scale = 1.0 + strength * (rnd(n) * 0.3 - 0.15)
    flip = torch.where(rnd(n) < 0.5, -1.0, 1.0)
    shift = strength * (rnd(n, 2) - 0.5) * 0.12
    cos, sin = torch.cos(angle) / scale, torch.sin(angle) / scale
    theta = torch.stack([torch.stack([cos * flip, -sin, shift[:, 0]], 1), torch.stack([sin * flip, cos, shift[:, 1]], 1)], 1)
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    out = F.grid_sample(x - grey, grid, mode="bilinear", padding_mode="zeros", align_corners=False) + grey
    # Light: a gain, a contrast about the crop's mean, a colour balance, noise (in [0, 1] units).
    std = torch.tensor(STD, device=dev).view(1, 3, 1, 1)
    gain = 1.0 + strength * (rnd(n, 1, 1, 1) * 0.5 - 0.25)
    balance = 1.0 + strength * (rnd(n, 3, 1, 1) * 0.16 - 0.08)
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 1.0 + strength * (rnd(n, 1, 1, 1) * 0.4 - 0.2)
    out = (out - mean) * contrast + mean
    out = (out + torch.tensor(MEAN, device=dev).view(1, 3, 1, 1) / std) * gain * balance - torch.tensor(MEAN, device=dev).view(1, 3, 1, 1) / std
    noise = torch.randn(out.shape, generator=gen).to(dev) * (0.02 * strength) / std
    return out + noise
