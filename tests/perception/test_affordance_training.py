"""`pickfirst train affordances --kind suction`: it learns, writes a model file that loads,
is deterministic per seed on CPU, resumes, and refuses what it cannot do."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from perception.affordance_training import (IGNORE, AffordanceTrainConfig, AffordanceTrainer, class_weights,
                                            load_affordance_model, load_grasp_scenes, load_suction_model,
                                            load_suction_views, target)
from perception.dataset import write_heightmap
from perception.metrics import LABEL_BAD, LABEL_GOOD, LABEL_UNLABELLED
from perception.nets.affordance import GRASP_DOWN_HEAD, GraspFCN, SuctionFCN
from sim.datagen import DatagenConfig, generate

ROOT = Path(__file__).resolve().parents[2]
SMALL = AffordanceTrainConfig(width=8, scale=0.5, steps=30, batch=2)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("affordance-data")
    summaries = generate(root, ["train"], 2, 5, DatagenConfig(objects=5, suction_trials=20, grasp_trials=8),
                         workers=1)
    for s in summaries:  # as `pickfirst sim datagen` does (sim does not import perception)
        write_heightmap(root / "train", s.scene)
    return root


def weighted_ce(net, views) -> float:
    w = class_weights(views.targets)
    with torch.no_grad():
        return float(F.cross_entropy(net(views.rgb(slice(None)), views.depth)[:, 0], views.targets, weight=w,
                                     ignore_index=IGNORE))


def test_the_target_takes_the_seal_labels_and_the_attempts_over_them():
    seal = np.array([[LABEL_GOOD, LABEL_BAD, LABEL_UNLABELLED, LABEL_GOOD]], np.uint8)
    trials = np.array([[LABEL_UNLABELLED, LABEL_GOOD, LABEL_UNLABELLED, LABEL_BAD]], np.uint8)
    assert target(trials, seal).tolist() == [[1, 1, IGNORE, 0]]
    assert target(trials, None).tolist() == [[IGNORE, 1, IGNORE, 0]]
    assert target(None, seal).tolist() == [[1, 0, IGNORE, 1]]


def test_the_loss_ignores_pixels_labelled_neither_a_hand_computed_case():
    # three pixels: good (logits 0, ln 3: p(good) = 3/4), bad (ln 3, 0: p(bad) = 3/4), and a
    # pixel labelled neither whose logits are as wrong as can be: it must not count
    logits = torch.tensor([[[0.0, math.log(3.0), 50.0]], [[math.log(3.0), 0.0, -50.0]]]).unsqueeze(0)  # (1, 2, 1, 3)
    t = torch.tensor([[[1, 0, IGNORE]]])
    w = class_weights(torch.tensor([1, 0, 0, 0]))  # 1 good, 3 bad: good weighs 3 times bad, mean 1
    assert w.tolist() == pytest.approx([0.5, 1.5])
    # with p(good) = 0.9 at the good pixel and p(bad) = 3/4 at the bad one
    logits[0, 1, 0, 0] = math.log(9.0)
    loss = F.cross_entropy(logits, t, weight=w, ignore_index=IGNORE)
    expected = (1.5 * -math.log(0.9) + 0.5 * -math.log(0.75)) / (1.5 + 0.5)
    assert float(loss) == pytest.approx(expected, rel=1e-6)


def test_a_tiny_training_then_eval_beats_chance(data, tmp_path):
    from perception.evaluation import evaluate_split

    model = tmp_path / "tiny.pt"
    AffordanceTrainer(data, AffordanceTrainConfig(width=8, scale=0.5, steps=60, batch=2, labels="seal"), model,
                      quiet=True).run()
    ev = evaluate_split(data, "train", suction_model=model, suction_labels="seal")
    fcn = ev.networks["suction FCN (tiny.pt), dense map"]
    chance = ev.suction_pixels["good"] / (ev.suction_pixels["good"] + ev.suction_pixels["bad"])
    assert chance < 0.1  # most labelled pixels are bad (the bin, edges)
    assert fcn["top 1%"].precision > 3 * chance


def test_training_lowers_the_loss_and_writes_a_model_that_loads(data, tmp_path):
    out = tmp_path / "suction.pt"
    record = AffordanceTrainer(data, SMALL, out, quiet=True).run()
    assert out.is_file() and out.stat().st_size < 5e6
    assert record["format"] == "pickfirst-affordance-model/1" and record["trained"]["steps"] == 30
    assert record["history"] and "val_top1" in record["history"][-1]
    views = load_suction_views(data)
    torch.manual_seed(SMALL.seed)
    untrained = SuctionFCN(SMALL.depth, SMALL.width, SMALL.scale).eval()
    trained = load_suction_model(out)
    assert weighted_ce(trained, views) < weighted_ce(untrained, views) - 0.05
    a = trained.affordance(views.rgb(slice(0, 1)), views.depth[:1])
    assert a.shape == (1, 1, 480, 640)


def test_deterministic_per_seed_and_a_finished_run_resumes_to_the_same_model(data, tmp_path):
    short = AffordanceTrainConfig(width=8, scale=0.25, steps=12, batch=1)
    a = AffordanceTrainer(data, short, tmp_path / "a.pt", quiet=True).run()
    b = AffordanceTrainer(data, short, tmp_path / "b.pt", quiet=True).run()
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    again = AffordanceTrainer(data, short, tmp_path / "a.pt", resume=True, quiet=True).run()
    assert all(torch.equal(a["state_dict"][k], again["state_dict"][k]) for k in a["state_dict"])
    with pytest.raises(ValueError, match="a checkpoint of 'suction-fcn' with 12 steps"):
        AffordanceTrainer(data, AffordanceTrainConfig(width=8, scale=0.25, steps=13, batch=1), tmp_path / "a.pt",
                          resume=True, quiet=True).run()


def test_bad_settings_and_data_are_one_line_and_exit_2(tmp_path):
    with pytest.raises(ValueError, match="kind must be one of suction, grasp"):
        AffordanceTrainConfig(kind="probe")
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "train", "affordances", "--data", str(tmp_path),
                           "--out", str(tmp_path / "m.pt")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.startswith("pickfirst: train affordances: ")
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "m.pt").exists()
    torch.save({"format": "something else"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not an affordance model"):
        load_suction_model(tmp_path / "x.pt")


def grasp_ce(net: GraspFCN, scenes) -> float:
    """The weighted cross-entropy of the network on every attempt's cell, in its rotation."""
    total, n = 0.0, 0
    w = class_weights(torch.from_numpy(np.concatenate([s.labels[:, 3] for s in scenes])))
    for s in scenes:
        with torch.no_grad():
            logits = net.rotation_logits(s.rgb(), s.height)[:, GRASP_DOWN_HEAD]  # (16, 2, H, W)
        for row, col, k, good in s.labels:
            total += float(F.cross_entropy(logits[k, :, row, col][None], torch.tensor([int(good)]), weight=w))
            n += 1
    return total / n


def test_the_grasp_fcn_learns_from_the_jaw_attempts_in_their_rotations(data, tmp_path):
    scenes = load_grasp_scenes(data)
    assert len(scenes) == 2 and all(set(s.labels[:, 2]) <= set(range(0, 16, 2)) for s in scenes)  # 8 angles
    config = AffordanceTrainConfig(kind="grasp", width=8, scale=0.5, steps=25, batch=2, lr=3e-3)
    record = AffordanceTrainer(data, config, tmp_path / "grasp.pt", quiet=True).run()
    assert record["kind"] == "grasp" and record["trained"]["heightmaps"] == 1
    trained = load_affordance_model(tmp_path / "grasp.pt")
    assert isinstance(trained, GraspFCN)
    torch.manual_seed(config.seed)
    untrained = GraspFCN(config.depth, config.width, scale=config.scale).eval()
    train_scene = [scenes[0]]  # the other one is held out
    assert grasp_ce(trained, train_scene) < grasp_ce(untrained, train_scene) - 0.05
    with pytest.raises(ValueError, match="not a suction affordance model"):
        load_suction_model(tmp_path / "grasp.pt")


def test_eval_affordances_scores_a_trained_suction_fcn_beside_the_baselines(data, tmp_path):
    model = tmp_path / "suction.pt"
    AffordanceTrainer(data, AffordanceTrainConfig(width=8, scale=0.25, steps=5, batch=1), model, quiet=True).run()
    proc = subprocess.run([sys.executable, "-m", "executive.cli", "eval", "affordances", "--data", str(data),
                           "--split", "train", "--suction-model", str(model), "--quiet", "--out", str(tmp_path / "t")],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| suction FCN (suction.pt), dense map")]
    assert len(rows) == 2  # the table and the counts behind it
    assert "geometric baseline, dense map" in proc.stdout
    counts = json.loads((tmp_path / "t" / "counts.json").read_text())["counts"]
    fcn = counts["suction FCN (suction.pt), dense map"]["suction"]
    assert fcn["top-1"]["tp"] + fcn["top-1"]["fp"] <= 4  # at most one labelled top pixel per view (2 scenes x 2)
    # against the dense seal labels (the bin itself bad) the top-1 pixels have labels; against
    # the sparse attempts they rarely do
    from perception.evaluation import evaluate_split

    dense = evaluate_split(data, "train", suction_model=model, suction_labels="seal")
    row = dense.networks["suction FCN (suction.pt), dense map"]
    assert row["top-1"].tp + row["top-1"].fp > 0 and dense.suction_pixels["good"] > 1000
    assert dense.suction_pixels["bad"] > 10 * dense.suction_pixels["good"]
    bad = subprocess.run([sys.executable, "-m", "executive.cli", "eval", "affordances", "--data", str(data),
                          "--split", "train", "--suction-model", str(tmp_path / "none.pt"), "--quiet"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "no such model file" in bad.stderr
