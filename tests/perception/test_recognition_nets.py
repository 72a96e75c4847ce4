"""The matching networks' parts: torchvision-compatible ResNets, the distance-ratio loss,
the multi-anchor switch, the recollection threshold, the augmentation."""
import math

import numpy as np
import pytest
import torch

from perception.nets.augment import augment
from perception.nets.matching import MatchingNet, distance_ratio_loss, multi_anchor_positive, normalise
from perception.nets.resnet import ResNet, load_state_dict_file
from perception.recognition_training import choose_threshold


@pytest.mark.parametrize("depth, params", [(18, 11_689_512), (34, 21_797_672), (50, 25_557_032)])
def test_resnets_at_torchvision_width_have_torchvision_parameter_counts(depth, params):
    # torchvision's resnet18/34/50 (1000 classes) have exactly these many parameters.
    model = ResNet(depth, 64, num_classes=1000)
    assert sum(p.numel() for p in model.parameters()) == params


def test_parameter_names_follow_torchvision():
    keys = list(ResNet(50, 64, num_classes=1000).state_dict())
    for name in ("conv1.weight", "bn1.running_mean", "layer1.0.conv3.weight", "layer1.0.downsample.0.weight",
                 "layer1.0.downsample.1.num_batches_tracked", "layer4.2.bn3.bias", "fc.weight", "fc.bias"):
        assert name in keys
    assert "layer2.0.downsample.0.weight" in ResNet(18, 64).state_dict()
    assert "layer1.0.downsample.0.weight" not in ResNet(18, 64).state_dict()  # 64 -> 64, stride 1: no projection


def test_a_torchvision_format_file_loads_with_its_classifier_dropped(tmp_path):
    torch.manual_seed(0)
    imagenet = ResNet(18, 64, num_classes=1000).eval()  # a torchvision-format state_dict, fc included
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(imagenet.state_dict(), path)
    trunk = ResNet(18, 64).eval()
    load_state_dict_file(trunk, path)
    x = torch.randn(2, 3, 64, 64)
    assert torch.allclose(trunk(x), imagenet(x))


def test_a_file_of_another_width_or_depth_is_refused_by_name(tmp_path):
    path = tmp_path / "w.pth"
    torch.save(ResNet(18, 64, num_classes=1000).state_dict(), path)
    with pytest.raises(ValueError, match="conv1.weight has shape .* width 16 .*ImageNet weights need width 64"):
        load_state_dict_file(ResNet(18, 16), path)
    with pytest.raises(ValueError, match="not a torchvision resnet50"):
        load_state_dict_file(ResNet(50, 64), path)
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a torch state_dict"):
        load_state_dict_file(ResNet(18, 64), tmp_path / "junk.pth")


def test_distance_ratio_loss_on_a_case_computed_by_hand():
    anchor = torch.tensor([[0.0, 0.0]])
    positive = torch.tensor([[1.0, 0.0]])  # |a - p| = 1
    negative = torch.tensor([[0.0, 2.0]])  # |a - n| = 2
    d_plus = math.e / (math.e + math.e ** 2)  # = 1 / (1 + e)
    d_minus = 1 - d_plus
    expected = d_plus ** 2 + (d_minus - 1) ** 2
    assert distance_ratio_loss(anchor, positive, negative).item() == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(0.144659, abs=1e-6)
    # Equal distances: d+ = d- = 1/2, loss 1/2; a far negative: loss tends to 0.
    assert distance_ratio_loss(anchor, positive, -positive).item() == pytest.approx(0.5)
    assert distance_ratio_loss(anchor, positive, torch.tensor([[30.0, 0.0]])).item() < 1e-10


def test_distance_ratio_loss_pulls_the_positive_in_and_pushes_the_negative_out():
    anchor = torch.zeros(1, 2, requires_grad=True)
    positive = torch.tensor([[1.0, 0.0]], requires_grad=True)
    negative = torch.tensor([[0.0, 2.0]], requires_grad=True)
    distance_ratio_loss(anchor, positive, negative).backward()
    assert positive.grad[0, 0] > 0  # moving the positive towards the anchor (-x) lowers the loss
    assert negative.grad[0, 1] < 0  # moving the negative away (+y) lowers it


def test_multi_anchor_switch_picks_the_nearest_real_product_image():
    anchor = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    products = torch.tensor([[[5.0, 0.0], [1.0, 0.0], [0.0, 0.0]],    # third row is padding
                             [[9.0, 0.0], [0.0, 0.0], [0.0, 0.0]]])
    counts = torch.tensor([2, 1])
    chosen = multi_anchor_positive(anchor, products, counts)
    assert chosen.tolist() == [[1.0, 0.0], [9.0, 0.0]]


def test_multi_anchor_switch_passes_gradient_to_the_chosen_image_only():
    anchor = torch.tensor([[0.0, 0.0]])
    products = torch.tensor([[[5.0, 0.0], [1.0, 0.0]]], requires_grad=True)
    multi_anchor_positive(anchor, products, torch.tensor([2])).sum().backward()
    assert products.grad.tolist() == [[[0.0, 0.0], [1.0, 1.0]]]


def test_guided_embedding_freezes_the_product_stream_and_its_statistics():
    net = MatchingNet(18, 8, guided=True, classes=5)
    assert not any(p.requires_grad for p in net.product.parameters())
    assert all(p.requires_grad for p in net.observed.parameters())
    net.train()
    assert net.observed.training and not net.product.training
    assert net.aux[-1].out_features == 5 and len([m for m in net.aux if isinstance(m, torch.nn.Linear)]) == 3
    siamese = MatchingNet(18, 8, shared=True)
    assert siamese.product_stream is siamese.observed
    with pytest.raises(ValueError):
        MatchingNet(18, 8, shared=True, guided=True)


def test_threshold_is_chosen_for_the_best_balanced_accuracy():
    score = np.array([0.1, 0.2, 0.28, 0.3, 0.9, 1.0, 0.25])
    known = np.array([True, True, True, True, False, False, False])
    t, acc = choose_threshold(score, known)
    # 0.25 is a novel sample among the known scores: the best cut keeps all known (t between 0.3 and 0.9).
    assert 0.3 < t < 0.9 and acc == pytest.approx(0.5 * (1.0 + 2 / 3))
    t, acc = choose_threshold(np.array([0.1, 0.5]), np.array([True, False]))
    assert 0.1 < t < 0.5 and acc == 1.0
    with pytest.raises(ValueError, match="known and of novel"):
        choose_threshold(np.array([0.1, 0.2]), np.array([True, True]))


def test_augmentation_keeps_the_grey_background_and_is_repeatable():
    img = np.full((2, 48, 48, 3), 128, np.uint8)
    img[:, 16:32, 16:32] = (200, 30, 30)
    x = normalise(torch.from_numpy(img))
    a = augment(x, torch.Generator().manual_seed(1))
    b = augment(x, torch.Generator().manual_seed(1))
    assert a.shape == x.shape and torch.equal(a, b)
    assert not torch.equal(a, augment(x, torch.Generator().manual_seed(2)))
    corner = a[:, :, :3, :3]  # background stays near grey (gain and noise move it a little)
    grey = normalise(torch.full((1, 1, 1, 3), 128, dtype=torch.uint8))
    assert (corner - grey).abs().max() < 1.5


def test_training_settings_are_checked():
    from perception.recognition_training import TrainConfig

    with pytest.raises(ValueError, match="method must be one of"):
        TrainConfig(method="resnet")
    with pytest.raises(ValueError, match="known_fraction must be in"):
        TrainConfig(known_fraction=1.5)
    with pytest.raises(ValueError, match="not both"):
        TrainConfig(product_weights="a.pth", teacher="b.pt")
