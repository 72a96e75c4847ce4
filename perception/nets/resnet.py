"""ResNet trunks with torchvision's parameter names, at any width.

The names (`conv1`, `bn1`, `layer1.0.conv1`, `layer2.0.downsample.0`, `fc`, ...) are
torchvision's, so `load_state_dict_file` takes an ImageNet `resnet18/34/50/101` state_dict a
lab saved elsewhere (`torch.save(torchvision.models.resnet50(weights=...).state_dict(),
FILE)`): nothing is downloaded here. `width` scales every layer's channels (64 =
torchvision's; the small models pickfirst trains and commits use 16, a 16th of the
parameters, so that training fits a 2-core machine and the file stays a few MB).
"""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

DEPTHS = {18: ("basic", (2, 2, 2, 2)), 34: ("basic", (3, 4, 6, 3)), 50: ("bottleneck", (3, 4, 6, 3)),
          101: ("bottleneck", (3, 4, 23, 3))}
TORCHVISION_WIDTH = 64
OUTPUT_STRIDES = (32, 16, 8)


def _dilate(stage: nn.Module, dilation: int) -> None:
    """Turn a stage's stride-2 into stride 1 and dilate its 3x3 convolutions (in place)."""
    for m in stage.modules():
        if isinstance(m, nn.Conv2d):
            if m.stride == (2, 2):
                m.stride = (1, 1)
            if m.kernel_size == (3, 3):
                m.dilation, m.padding = (dilation, dilation), (dilation, dilation)


def _conv3(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 3, stride, 1, bias=False)


def _conv1(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(cin, cout, 1, stride, bias=False)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = _conv3(cin, planes, stride)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3(planes, planes)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin: int, planes: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.conv1 = _conv1(cin, planes)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = _conv3(planes, planes, stride)  # stride on the 3x3, as torchvision (v1.5)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = _conv1(planes, planes * 4)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = downsample

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """A ResNet trunk; `forward` gives the pooled features (batch, `feature_dim`).

    `num_classes` > 0 adds torchvision's `fc` classifier (1000 for an ImageNet file);
    the matching networks use the pooled features only and have none.
    """

    def __init__(self, depth: int = 18, width: int = 16, num_classes: int = 0, output_stride: int = 32):
        super().__init__()
        if depth not in DEPTHS:
            raise ValueError(f"ResNet depth must be one of {sorted(DEPTHS)}, got {depth}")
        if output_stride not in OUTPUT_STRIDES:
            raise ValueError(f"output_stride must be one of {OUTPUT_STRIDES}, got {output_stride}")
        if width < 4:
            raise ValueError(f"ResNet width must be >= 4, got {width}")
        kind, counts = DEPTHS[depth]
        block = BasicBlock if kind == "basic" else Bottleneck
        self.depth, self.width = depth, width
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        cin = width
        for k, n in enumerate(counts):
            planes = width * 2 ** k
            stride = 1 if k == 0 else 2
            down = None
            if stride != 1 or cin != planes * block.expansion:
                down = nn.Sequential(_conv1(cin, planes * block.expansion, stride), nn.BatchNorm2d(planes * block.expansion))
            layers = [block(cin, planes, stride, down)]
            cin = planes * block.expansion
            layers += [block(cin, planes) for _ in range(n - 1)]
            setattr(self, f"layer{k + 1}", nn.Sequential(*layers))
        # Output stride 16 or 8 (DeepLab's dilated trunk): the last one or two stages keep
        # their input's resolution and dilate their 3x3 convolutions instead of striding,
        # so a dense map is not upsampled from 1/32 of the image. No parameter changes:
        # torchvision's files load the same.
        self.output_stride = int(output_stride)
        dilated = {32: (), 16: ("layer4",), 8: ("layer3", "layer4")}[self.output_stride]
        for k, name in enumerate(dilated):
            _dilate(getattr(self, name), 2 * (k + 1) if len(dilated) == 2 else 2)
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.feature_dim = cin
        self.fc = nn.Linear(cin, num_classes) if num_classes > 0 else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The last feature map (batch, `feature_dim`, H / s, W / s), s the output stride:
        what a fully convolutional network builds on (perception/nets/affordance.py)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.flatten(self.avgpool(self.features(x)), 1)



def load_state_dict_file(model: ResNet, path: str | Path) -> None:
    """Load a torchvision-format ResNet state_dict saved with `torch.save` into `model`.

    The file must match the trunk's depth and width exactly (an ImageNet file needs
    width 64); its `fc.*` classifier is ignored when the trunk has none. A mismatch is
    a ValueError naming what differs.
    """
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except Exception as exc:  # a corrupt or foreign file
        raise ValueError(f"{path}: not a torch state_dict file: {exc}") from exc
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a state_dict (a dict of tensors), got {type(state).__name__}")
    if model.fc is None:
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    extra = [k for k in state if k not in own]
    if missing or extra:
        raise ValueError(f"{path}: not a torchvision resnet{model.depth} state_dict"
                         f" (missing {missing[:3]}, unexpected {extra[:3]})")
    for k, v in own.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise ValueError(f"{path}: {k} has shape {tuple(state[k].shape)}, the resnet{model.depth} of width "
                             f"{model.width} expects {tuple(v.shape)} (ImageNet weights need width {TORCHVISION_WIDTH})")
    model.load_state_dict(state, strict=True)
