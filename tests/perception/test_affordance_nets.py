"""The affordance FCNs: shapes, torchvision parameter names, the 16 rotations batched and
turned back, determinism on CPU."""
from __future__ import annotations

import math

import pytest
import torch

from perception.nets.affordance import FLUSH_GRASP_HEAD, GRASP_DOWN_HEAD, AffordanceFCN, GraspFCN, SuctionFCN, rotate
from perception.nets.resnet import ResNet, load_state_dict_file


def image(h: int, w: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, 3, h, w, generator=g), 0.4 + 0.2 * torch.rand(1, 1, h, w, generator=g)


def test_the_suction_map_has_the_images_size_at_full_and_half_resolution():
    color, depth = image(480, 640)
    for scale in (1.0, 0.5):
        torch.manual_seed(0)
        net = SuctionFCN(scale=scale).eval()
        with torch.no_grad():
            a = net.affordance(color, depth)
        assert a.shape == (1, 1, 480, 640) and float(a.min()) >= 0.0 and float(a.max()) <= 1.0


def test_bad_inputs_are_clear_errors():
    net = SuctionFCN().eval()
    color, depth = image(64, 64)
    with pytest.raises(ValueError, match=r"expected color \(B, 3, H, W\) and depth \(B, 1, H, W\)"):
        net(color, color)
    with pytest.raises(ValueError, match="differ in batch or size"):
        net(color, depth[:, :, :32])
    with pytest.raises(ValueError, match="scale must be in"):
        SuctionFCN(scale=2.0)
    with pytest.raises(ValueError, match="depth must be one of"):
        SuctionFCN(depth=20)


def test_the_towers_keep_torchvisions_names_and_load_an_imagenet_file(tmp_path):
    net = AffordanceFCN(depth=18, width=64)
    names = set(net.state_dict())
    assert {"color.conv1.weight", "color.layer1.0.conv1.weight", "color.layer4.1.bn2.running_var",
            "depth.conv1.weight", "depth.layer2.0.downsample.0.weight"} <= names
    # a torchvision-format resnet18 file (fc included) loads into either tower
    imagenet = ResNet(18, 64, num_classes=1000)
    torch.nn.init.constant_(imagenet.conv1.weight, 0.125)
    path = tmp_path / "resnet18.pth"
    torch.save(imagenet.state_dict(), path)
    load_state_dict_file(net.color, path)
    assert torch.all(net.color.conv1.weight == 0.125) and not torch.all(net.depth.conv1.weight == 0.125)
    for depth in (34, 50, 101):
        assert ResNet(depth, 4).depth == depth  # every trunk the issue names is there


def test_a_dilated_trunk_keeps_the_resolution_and_the_parameter_names(tmp_path):
    x = torch.zeros(1, 3, 240, 320)
    for stride in (32, 16, 8):
        assert ResNet(18, 8, output_stride=stride).features(x).shape[2:] == (-(-240 // stride), 320 // stride)
    for depth in (18, 50):  # basic and bottleneck blocks
        plain, dilated = ResNet(depth, 8), ResNet(depth, 8, output_stride=8)
        assert dilated.features(x).shape[2:] == (30, 40)
        assert {k: v.shape for k, v in plain.state_dict().items()} == \
            {k: v.shape for k, v in dilated.state_dict().items()}
    # an ImageNet file (stride 32, torchvision's layout) loads into a dilated tower
    path = tmp_path / "resnet18.pth"
    torch.save(ResNet(18, 64, num_classes=1000).state_dict(), path)
    load_state_dict_file(AffordanceFCN(18, 64, output_stride=8).color, path)
    with pytest.raises(ValueError, match="output_stride must be one of"):
        ResNet(18, 8, output_stride=4)
    # the map of a dilated FCN follows a small object: a 24-pixel square moves its peak
    torch.manual_seed(0)
    net = SuctionFCN(18, 8, 1.0, output_stride=8).eval()
    color, depth = torch.zeros(1, 3, 96, 96), torch.full((1, 1, 96, 96), 0.6)
    peaks = []
    for c0 in (10, 60):
        d = depth.clone()
        d[..., 36:60, c0:c0 + 24] = 0.5
        with torch.no_grad():
            a = net.affordance(color, d)[0, 0]
        peaks.append(float((a - net.affordance(color, depth)[0, 0]).abs().sum(0).argmax()))
    assert peaks[0] < 48 <= peaks[1]


def test_sixteen_rotations_in_one_batch_equal_one_at_a_time():
    torch.manual_seed(1)
    net = GraspFCN(width=8).eval()
    color, height = image(60, 90, seed=2)
    with torch.no_grad():
        maps = net(color, height)
        assert maps.shape == (16, 2, 60, 90)
        assert torch.allclose(net.angles()[[0, 4, 8]], torch.tensor([0.0, math.pi / 4, math.pi / 2]))
        # the same through a loop: rotation k on its own, turned back and cropped as the batch is
        side = int(math.ceil(math.hypot(60, 90) / 32.0)) * 32
        top, left = (side - 60) // 2, (side - 90) // 2
        pad = (left, side - 90 - left, top, side - 60 - top)
        stacked = torch.cat([torch.nn.functional.pad(color, pad), torch.nn.functional.pad(height, pad)], 1)
        for k in (0, 5, 11):
            a = net.angles()[k:k + 1]
            turned = rotate(stacked, a)
            logits = net.net(turned[:, :3], turned[:, 3:]).reshape(1, 4, side, side)
            one = torch.softmax(rotate(logits, -a).reshape(1, 2, 2, side, side), dim=2)[:, :, 1]
            assert torch.allclose(one[0, :, top:top + 60, left:left + 90], maps[k], atol=1e-5)
            # and the rotations training asks for alone are those of the whole batch
            assert torch.allclose(net.rotation_logits(color, height, [k])[0],
                                  net.rotation_logits(color, height)[k], atol=1e-5)
        assert net.rotation_of(math.pi / 4) == 4 and net.rotation_of(math.pi) == 0
        assert net.rotation_of(-math.pi / 16) == 15


def test_a_quarter_turn_of_the_heightmap_is_a_quarter_turn_of_the_jaws():
    # the jaws at angle a over a heightmap turned a quarter (rot90: counter-clockwise as shown)
    # see what the jaws at a + 90 degrees see over the original: rotation k there is rotation
    # k + 8 here, turned the same quarter
    torch.manual_seed(3)
    net = GraspFCN(width=8).eval()
    color, height = image(64, 64, seed=4)
    with torch.no_grad():
        maps = net(color, height)
        turned = net(torch.rot90(color, 1, (2, 3)), torch.rot90(height, 1, (2, 3)))
    inner = (slice(8, 56), slice(8, 56))  # away from the border, where resampling differs
    for k in (0, 3):
        expected = torch.rot90(maps[k + 8, GRASP_DOWN_HEAD], 1, (0, 1))
        assert torch.allclose(turned[k, GRASP_DOWN_HEAD][inner], expected[inner], atol=2e-2)
        # and it is not so for any other rotation: the test can tell them apart
        other = torch.rot90(maps[k + 4, GRASP_DOWN_HEAD], 1, (0, 1))
        assert not torch.allclose(turned[k, GRASP_DOWN_HEAD][inner], other[inner], atol=2e-2)
    assert FLUSH_GRASP_HEAD == 1


def test_deterministic_per_seed_on_cpu():
    color, depth = image(96, 128)
    outs = []
    for _ in range(2):
        torch.manual_seed(7)
        net = SuctionFCN(width=8).eval()
        with torch.no_grad():
            outs.append(net.affordance(color, depth))
    assert torch.equal(outs[0], outs[1])
