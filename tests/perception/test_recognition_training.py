"""Training the matching networks on a small generated data set: a train-then-eval run well
above chance, the model file, resume, determinism, DDP with two processes, the CLI."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from perception.errors import PerceptionInputError
from perception.recognition_eval import _only_net
from perception.recognition_crops import crop_set, validation_split
from perception.recognition_model import LearnedRecognizer, load_model_record
from perception.recognition_training import TrainConfig, Trainer
from perception.train_loop import Distributed, Phase, train_phase

ROOT = Path(__file__).resolve().parents[2]
POOL = 12  # generated products: 11 trained on, 1 kept out as a novel stand-in (every 10th)
TINY = dict(depth=18, width=8, image_size=48, batch=16, teacher_steps=120, steps=80, checkpoint_every=40,
            validate_every=40, seed=1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from sim.arc_items import read_items
    from sim.datagen.recognition import RecognitionConfig, generate

    out = tmp_path_factory.mktemp("recognition")
    empty = tmp_path_factory.mktemp("no-arc-items")
    generate(out, ["train"], RecognitionConfig(samples_per_item=3, pool_items=POOL, image_size=96, seed=3),
             items=read_items(empty))
    return out


@pytest.fixture(scope="module")
def two_stage(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "two-stage.pt"
    Trainer(data, TrainConfig(method="two-stage", **TINY), out, quiet=True).run()
    return out


def test_validation_keeps_a_novel_identity_and_a_pose_of_every_known_one(data):
    crops = crop_set(data, "train", 48)
    val = validation_split(crops)
    assert len(val.novel_ids) == 1 and len(val.train_ids) == POOL - 1
    assert len(val.known_samples) == POOL - 1  # one held-out sample per trained identity
    held = set(val.known_samples) | set(val.novel_samples)
    assert not held & set(crops.view_sample[val.train_views])  # no held-out view is trained on
    assert not set(crops.view_item[val.train_views]) & set(val.novel_ids)


def test_two_stage_model_file_and_recognition_well_above_chance(data, two_stage):
    record = load_model_record(two_stage)
    assert record["method"] == "two-stage" and set(record["nets"]) == {"k", "n"}
    assert record["nets"]["k"]["product"] == record["nets"]["n"]["product"]  # one frozen teacher, stored once
    assert record["recollection"]["validation_samples"] == {"known": POOL - 1, "novel": 3}
    assert np.isfinite(record["recollection"]["threshold"])
    assert sorted(record["streams"]) == ["k.observed", "n.observed", "teacher"]
    # Held-out poses of the trained identities and the novel stand-in, among all 12 (chance: 1 in 12).
    crops = crop_set(data, "train", 48)
    val = validation_split(crops)
    items = [(n, list(p)) for n, p in zip(crops.names, crops.products)]
    n_net = LearnedRecognizer(_only_net(record, "n"))
    both = LearnedRecognizer.load(two_stage)
    for rec in (n_net, both):
        rec.index(items)

    def right(rec, samples):
        return sum(rec.answer(list(crops.views[crops.view_sample == s])).name == crops.names[crops.sample_item[s]]
                   for s in samples)
    assert right(n_net, val.known_samples) >= 6, "N-net: fewer than 6 of 11 held-out poses"
    mixed = right(both, np.concatenate([val.known_samples, val.novel_samples]))
    assert mixed >= 6, f"two-stage: {mixed} of 14"


def test_training_is_deterministic_per_seed(data, tmp_path):
    cfg = dict(TINY, teacher_steps=20, steps=10)
    a = Trainer(data, TrainConfig(method="n-net", **cfg), tmp_path / "a.pt", quiet=True).run()
    b = Trainer(data, TrainConfig(method="n-net", **cfg), tmp_path / "b.pt", quiet=True).run()
    for name in a["streams"]:
        for k in a["streams"][name]:
            assert torch.equal(a["streams"][name][k], b["streams"][name][k]), (name, k)


def _toy_phase(tmp_path, stop_after=None):
    """A tiny regression trained by train_phase; `stop_after` steps interrupts it (as Ctrl-C would)."""
    torch.manual_seed(0)
    module = torch.nn.Linear(3, 1)
    calls = {"n": 0}

    def loss(m, rng, gen):
        calls["n"] += 1
        if stop_after is not None and calls["n"] > stop_after:
            raise KeyboardInterrupt
        x = torch.from_numpy(rng.normal(size=(8, 3))).float() + torch.randn(8, 3, generator=gen)
        return ((m(x) - x.sum(dim=1, keepdim=True)) ** 2).mean()

    return module, loss


def test_resume_continues_exactly_where_the_interrupted_run_stopped(tmp_path):
    phase = lambda: Phase("toy", 30, checkpoint_every=10, log_every=100)  # noqa: E731
    common = dict(seed=4, device=torch.device("cpu"), distributed=Distributed(), quiet=True)
    whole, loss = _toy_phase(tmp_path)
    train_phase(whole, phase(), loss, checkpoint=tmp_path / "whole.pt", resume=False, **common)
    broken, loss = _toy_phase(tmp_path, stop_after=25)
    with pytest.raises(KeyboardInterrupt):
        train_phase(broken, phase(), loss, checkpoint=tmp_path / "part.pt", resume=False, **common)
    assert torch.load(tmp_path / "part.pt", weights_only=False)["step"] == 20  # the last checkpoint
    resumed, loss = _toy_phase(tmp_path)
    train_phase(resumed, phase(), loss, checkpoint=tmp_path / "part.pt", resume=True, **common)
    assert torch.equal(resumed.weight, whole.weight) and torch.equal(resumed.bias, whole.bias)
    with pytest.raises(ValueError, match="not of 'toy' with 40"):
        train_phase(resumed, Phase("toy", 40), loss, checkpoint=tmp_path / "part.pt", resume=True, **common)


def test_torchrun_trains_with_two_cpu_processes(data, tmp_path):
    out = tmp_path / "ddp.pt"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29531",
           "-m", "executive.cli", "train", "recognition", "--data", str(data), "--out", str(out),
           "--method", "n-net", "--width", "8", "--image-size", "48", "--batch", "8",
           "--teacher-steps", "6", "--steps", "6", "--quiet"]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    record = load_model_record(out)
    assert record["trained"]["processes"] == 2
    assert record["method"] == "n-net"


def test_cli_names_a_missing_data_set_and_a_bad_setting(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "executive.cli", "train", "recognition", *args],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
    proc = run("--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "m.pt"))
    assert proc.returncode == 2 and "nothing" in proc.stderr and "Traceback" not in proc.stderr
    proc = run("--data", str(tmp_path), "--out", str(tmp_path / "m.pt"), "--device", "tpu")
    assert proc.returncode == 2 and "device must be cpu or cuda" in proc.stderr


def test_a_corrupt_product_image_leaves_its_item_out_and_features_are_cached(data, two_stage, tmp_path, caplog):
    crops = crop_set(data, "train", 48)
    catalog = json.loads((data / "products" / "catalog.json").read_text())
    import cv2
    items = []
    for entry in catalog:
        imgs = [cv2.imread(str(data / "products" / entry["name"] / f"{k}.png"))[..., ::-1].copy()
                for k in range(entry["images"])]
        items.append((entry["name"], imgs))
    broken = items[0][0]
    items[0] = (broken, [np.zeros((40, 40, 3), np.uint8)] * len(items[0][1]))  # all black: no product on the backdrop
    rec = LearnedRecognizer.load(two_stage)
    with caplog.at_level("WARNING"):
        left_out = rec.index(items, cache_dir=tmp_path / "features")
    assert left_out == [broken] and broken not in rec.names and broken in caplog.text
    assert len(list((tmp_path / "features").glob("*.npz"))) == 1
    again = LearnedRecognizer.load(two_stage)
    import perception.recognition_model as rm
    real = rm.embed
    rm.embed = lambda *a, **k: (_ for _ in ()).throw(AssertionError("product features recomputed"))
    try:
        again.index(items, cache_dir=tmp_path / "features")  # read back, not recomputed
    finally:
        rm.embed = real
    view = list(crops.views[:2])
    assert again.answer(view).distances == pytest.approx(rec.answer(view).distances)
    with pytest.raises(PerceptionInputError, match="no item has a usable"):
        LearnedRecognizer.load(two_stage).index([(broken, [np.zeros((40, 40, 3), np.uint8)])])


def test_each_net_carries_a_colour_temperature_chosen_on_validation(two_stage):
    record = load_model_record(two_stage)
    for key in ("k", "n"):
        t = record["nets"][key]["colour_temperature"]
        assert t is None or t > 0  # None: the validation data said the colour adds nothing
        if t is not None:
            assert set(record["validation"][key]["with_colour"]) >= {"val_known", "val_novel"}


def _with_colour_temperature(path, t, out):
    record = load_model_record(path)
    for net in record["nets"].values():
        net["colour_temperature"] = t
    torch.save(record, out)
    return out


def test_a_colour_match_decides_between_items_the_network_cannot_tell_apart(two_stage, tmp_path):
    red = np.full((40, 40, 3), 245, np.uint8)
    red[8:32, 8:32] = (200, 20, 20)
    blue = red.copy()
    blue[8:32, 8:32] = (20, 20, 200)
    items = [("red", [red]), ("blue", [blue])]
    plain = LearnedRecognizer.load(_with_colour_temperature(two_stage, None, tmp_path / "plain.pt"))
    fused = LearnedRecognizer.load(_with_colour_temperature(two_stage, 0.05, tmp_path / "fused.pt"))
    assert not plain.fuses_colour and fused.fuses_colour
    for rec in (plain, fused):
        rec.index(items)
    crops = [np.full((48, 48, 3), 128, np.uint8)]  # a grey crop: the network sees neither colour
    colour = {"red": 0.9, "blue": 0.1}
    answer, net_answer = fused.answer(crops, colour), plain.answer(crops)
    assert answer.name == "blue"
    gap = answer.distances["red"] - answer.distances["blue"]
    net_gap = net_answer.distances["red"] - net_answer.distances["blue"]
    assert gap - net_gap == pytest.approx(0.8 / 0.05, rel=1e-4)  # the colour's log-likelihood, added
    assert plain.answer(crops, colour).distances == pytest.approx(net_answer.distances)  # none chosen


def test_eval_prints_the_two_stage_rows_beside_the_colour_matcher(data, two_stage):
    from perception.recognition_eval import markdown, table3

    table = table3(data, "train", models=[two_stage])
    rows = table["rows"]
    for name in ("colour histogram", "Two-stream + GE + MP (N-net)", "N-net + AC (K-net)", "Two-stage K-net + N-net",
                 "Two-stage K-net + N-net + weight"):
        assert name in rows and 0.0 <= rows[name]["mixed"] <= 100.0
    assert rows["Two-stage K-net + N-net + weight"]["counts"]["known"][1] == table["samples"]  # pool items: known
    assert "| Two-stage K-net + N-net |" in markdown(table)


def test_eval_adds_the_rows_fused_with_the_colour_matcher(data, two_stage, tmp_path):
    from perception.recognition_eval import table3

    model = _with_colour_temperature(two_stage, 0.05, tmp_path / "fused.pt")
    rows = table3(data, "train", models=[model])["rows"]
    for name in ("Two-stage K-net + N-net", "Two-stage K-net + N-net + colour",
                 "Two-stage K-net + N-net + colour + weight", "N-net + AC (K-net) + colour"):
        assert name in rows and 0.0 <= rows[name]["mixed"] <= 100.0
    assert not any("colour" in name for name in table3(data, "train", models=[
        _with_colour_temperature(two_stage, None, tmp_path / "plain.pt")])["rows"] if "histogram" not in name)


def test_the_runner_builds_what_the_deployment_names(two_stage, caplog):
    from types import SimpleNamespace

    from executive.recognizers import build_recognizer
    from perception.recognition import ProductIndex

    red = np.zeros((40, 40, 3), np.uint8)
    red[10:30, 10:30] = (200, 20, 20)
    blank = np.zeros((40, 40, 3), np.uint8)
    items = [("red", [red, blank]), ("ghost", [blank])]
    with caplog.at_level("WARNING"):
        colour = build_recognizer(SimpleNamespace(recognizer="colour", recognition_model=""), items)
    assert isinstance(colour, ProductIndex) and colour.names == ["red"] and "ghost" in caplog.text
    learned = build_recognizer(SimpleNamespace(recognizer="two-stage", recognition_model=str(two_stage)), items)
    assert learned.names == ["red"] and learned.two_stage
    with pytest.raises(PerceptionInputError, match="a 'two-stage' model, not the 'n-net'"):
        build_recognizer(SimpleNamespace(recognizer="n-net", recognition_model=str(two_stage)), items)


def test_the_shipped_model_is_small_and_knows_the_known_arc_items():
    from executive.config import SHIPPED_RECOGNITION_MODEL

    record = load_model_record(SHIPPED_RECOGNITION_MODEL)
    assert record["method"] == "two-stage" and SHIPPED_RECOGNITION_MODEL.stat().st_size < 6_000_000
    from sim.arc_items import KNOWN_ITEMS, NOVEL_ITEMS

    known = set(record["known"])
    assert set(KNOWN_ITEMS) <= known and not set(NOVEL_ITEMS) & known  # no novel item was ever trained on
    assert all(net["colour_temperature"] > 0 for net in record["nets"].values())  # fused with the colour matcher
