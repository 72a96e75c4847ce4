"""The paper's affordance networks (Zeng et al. 2018, "Multi-Affordance Grasping"):
fully convolutional, two ResNet towers, dense maps.

`AffordanceFCN`: a colour tower (RGB, ImageNet-normalised) and a depth tower (the depth
cloned to three channels, DDD, normalised), both ResNet trunks with torchvision's
parameter names (`color.layer1.0.conv1.weight`, ...: an ImageNet file loads into either
with `resnet.load_state_dict_file`), their last feature maps concatenated, three
convolution layers, bilinear upsampling to the input size, and per head two logits
(negative, positive) per pixel. The affordance is the positive class's softmax.

- `SuctionFCN` runs it on a camera's RGB-D image (640 x 480), one head: suction.
- `GraspFCN` runs it on the RGB-D heightmap rotated to `rotations` (16) angles before the
  network, so the network only ever predicts horizontal grasps (the paper: the designs
  that predicted orientations with n branches or a rotated feature map did not converge
  with little data), all rotations in one batch. Two heads share the trunk: a parallel-jaw
  grasp down, and a flush grasp, the same jaws closing against a wall: what the fingers
  meet is the same geometry, the head tells which primitive it is for (one trunk learns
  from both primitives' labels; a separate network would see half the data).

`scale` = 0.5 runs the towers at half resolution (the maps still come out at the input's
size): four times less work, for training and inference on a 2-core CPU. `output_stride`
(32, 16 or 8) is the trunks' (perception.nets.resnet: the last stages dilated instead of
strided). At 32, as the paper's ResNet-101, a half-resolution 640 x 480 view's map is
upsampled from 10 x 8 features: blocks of 64 pixels, larger than most objects in the
bin; the trained models use 8.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from perception.nets.resnet import ResNet

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _block(cin: int, cout: int, kernel: int) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, kernel, padding=kernel // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]


class AffordanceFCN(nn.Module):
    """Two ResNet towers -> concatenated features -> three convolutions -> bilinear up.

    forward(color (B, 3, H, W) in [0, 1], depth (B, 1, H, W) metres) -> logits
    (B, heads, 2, H, W); `affordance(...)` -> (B, heads, H, W) probabilities.
    `depth_mean` / `depth_std`: what the depth (or height) is normalised with (metres).
    """

    def __init__(self, depth: int = 18, width: int = 16, heads: int = 1, scale: float = 1.0,
                 depth_mean: float = 0.5, depth_std: float = 0.2, output_stride: int = 32) -> None:
        super().__init__()
        if heads < 1:
            raise ValueError(f"heads must be >= 1, got {heads}")
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"scale must be in (0, 1] (1: full resolution, 0.5: half), got {scale}")
        if not depth_std > 0.0:
            raise ValueError(f"depth_std must be positive, got {depth_std}")
        self.color = ResNet(depth, width, output_stride=output_stride)
        self.depth = ResNet(depth, width, output_stride=output_stride)
        self.heads, self.scale = int(heads), float(scale)
        self.depth_mean, self.depth_std = float(depth_mean), float(depth_std)
        c = 2 * self.color.feature_dim
        mid = max(c // 4, 16)
        self.head = nn.Sequential(*_block(c, mid, 3), *_block(mid, mid, 3), nn.Conv2d(mid, 2 * self.heads, 1))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        if color.dim() != 4 or color.shape[1] != 3 or depth.dim() != 4 or depth.shape[1] != 1:
            raise ValueError(f"expected color (B, 3, H, W) and depth (B, 1, H, W), got {tuple(color.shape)} "
                             f"and {tuple(depth.shape)}")
        if color.shape[0] != depth.shape[0] or color.shape[2:] != depth.shape[2:]:
            raise ValueError(f"color {tuple(color.shape)} and depth {tuple(depth.shape)} differ in batch or size")
        size = color.shape[2:]
        x_c = (color - self.mean) / self.std
        x_d = ((depth - self.depth_mean) / self.depth_std).expand(-1, 3, -1, -1)  # DDD
        if self.scale < 1.0:
            x_c = F.interpolate(x_c, scale_factor=self.scale, mode="bilinear", align_corners=False)
            x_d = F.interpolate(x_d, scale_factor=self.scale, mode="bilinear", align_corners=False)
        features = torch.cat([self.color.features(x_c), self.depth.features(x_d)], dim=1)
        logits = F.interpolate(self.head(features), size=size, mode="bilinear", align_corners=False)
        return logits.view(logits.shape[0], self.heads, 2, *size)

    def affordance(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.forward(color, depth), dim=2)[:, :, 1]


class SuctionFCN(AffordanceFCN):
    """Suction affordance per pixel of a camera's RGB-D image (depth in metres from the camera)."""

    def __init__(self, depth: int = 18, width: int = 16, scale: float = 1.0, output_stride: int = 32) -> None:
        super().__init__(depth, width, heads=1, scale=scale, depth_mean=0.5, depth_std=0.2,
                         output_stride=output_stride)


GRASP_DOWN_HEAD, FLUSH_GRASP_HEAD = 0, 1


def rotate(images: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Each image of a (N, C, S, S) batch turned by its angle (radians, counter-clockwise in
    the image as displayed), about its centre; what comes in from outside is zero."""
    cos, sin = torch.cos(angles), torch.sin(angles)
    zero = torch.zeros_like(angles)
    theta = torch.stack([torch.stack([cos, -sin, zero], 1), torch.stack([sin, cos, zero], 1)], 1)
    grid = F.affine_grid(theta.to(images.dtype), list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class GraspFCN(nn.Module):
    """Grasp affordances at `rotations` angles of the jaws over an RGB-D heightmap.

    forward(color (1, 3, H, W) in [0, 1], height (1, 1, H, W) metres above the floor) ->
    (rotations, 2, H, W) probabilities: [k, GRASP_DOWN_HEAD] is a grasp down with the jaws
    closing along the heightmap's x axis turned by `angles()[k]` towards its +y (the data
    sets' angle: counter-clockwise about +z in the world, the heightmap's rows being +y),
    [k, FLUSH_GRASP_HEAD] a flush grasp the same way. The heightmap is padded to the square its diagonal spans, so
    no rotation cuts a corner off, turned, run through the network in one batch, turned
    back and cropped.
    """

    def __init__(self, depth: int = 18, width: int = 16, rotations: int = 16, scale: float = 1.0,
                 output_stride: int = 32) -> None:
        super().__init__()
        if rotations < 1:
            raise ValueError(f"rotations must be >= 1, got {rotations}")
        self.rotations = int(rotations)
        self.net = AffordanceFCN(depth, width, heads=2, scale=scale, depth_mean=0.03, depth_std=0.05,
                                 output_stride=output_stride)

    def angles(self) -> torch.Tensor:
        """The jaws' closing directions, radians: half a turn in `rotations` steps (the jaws
        are symmetric: a grasp at a and a + pi is the same)."""
        return torch.arange(self.rotations, dtype=torch.float32) * (math.pi / self.rotations)

    def forward(self, color: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.rotation_logits(color, height), dim=2)[:, :, 1]

    def rotation_logits(self, color: torch.Tensor, height: torch.Tensor,
                        rotations: torch.Tensor | None = None) -> torch.Tensor:
        """(len(rotations), heads, 2, H, W) logits for the given rotation indices (all by
        default), turned back onto the heightmap: what training takes its loss on."""
        if color.dim() != 4 or color.shape[0] != 1 or height.shape[0] != 1:
            raise ValueError(f"one heightmap at a time: expected (1, 3, H, W) and (1, 1, H, W), got "
                             f"{tuple(color.shape)} and {tuple(height.shape)}")
        index = torch.arange(self.rotations) if rotations is None else torch.as_tensor(rotations).long()
        h, w = color.shape[2:]
        side = int(math.ceil(math.hypot(h, w) / 32.0)) * 32  # the diagonal, a multiple of the trunk's stride
        top, left = (side - h) // 2, (side - w) // 2
        pad = (left, side - w - left, top, side - h - top)
        stacked = torch.cat([F.pad(color, pad), F.pad(height, pad)], dim=1).expand(len(index), -1, -1, -1)
        angles = self.angles()[index].to(color.device)
        turned = rotate(stacked, angles)
        logits = self.net(turned[:, :3], turned[:, 3:])  # (R, heads, 2, side, side)
        r, heads = logits.shape[:2]
        back = rotate(logits.reshape(r, heads * 2, side, side), -angles).reshape(r, heads, 2, side, side)
        return back[..., top:top + h, left:left + w]

    def rotation_of(self, angle: float) -> int:
        """The rotation index nearest a grasp angle (radians, the jaws' closing direction,
        counter-clockwise from the heightmap's +x towards +y, modulo half a turn)."""
        step = math.pi / self.rotations
        return int(round((angle % math.pi) / step)) % self.rotations
