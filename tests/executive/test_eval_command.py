"""`pickfirst eval affordances` (and `pickfirst sim datagen` feeding it): counts on a
hand-made data set whose answers are known, clear errors for an incomplete one."""
from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from executive.cli import main
from perception.dataset import check_split
from perception.evaluation import DENSE, RANKED, evaluate_split
from sim.datagen.writer import FORMAT, write_json, write_view

FX, W, H = 300.0, 320, 240
CX, CY = (W - 1) / 2, (H - 1) / 2
CAMERA_Z = 0.75
BOX_HALF, BOX_TOP = 0.03, 0.05  # a 6 cm box, 5 cm tall, under the camera
INNER = 10  # labelled: |u - cx|, |v - cy| <= 10 (20 x 20 pixels); the box top spans +-12.9 px at 0.70 m
GRID = {"bounds": {"x": [-0.3, 0.3], "y": [-0.2, 0.2], "z": [0.0, 0.3]}, "resolution": 0.002, "shape": [200, 300]}


def top_down_view(with_box: bool) -> tuple[np.ndarray, np.ndarray]:
    """Colour and depth of a camera 0.75 m above the floor looking straight down."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    depth = np.full((H, W), CAMERA_Z, np.float32)
    color = np.zeros((H, W, 3), np.uint8)
    color[:] = (200, 60, 50)
    if with_box:
        d = CAMERA_Z - BOX_TOP
        on = (np.abs((u - CX) / FX * d) <= BOX_HALF) & (np.abs((v - CY) / FX * d) <= BOX_HALF)
        depth[on] = d
        color[on] = (30, 60, 220)
    return color, depth


def heightmap_box() -> np.ndarray:
    h = np.zeros((200, 300), np.float32)
    h[75:125, 140:160] = 0.05  # 4 cm along x, 10 cm along y: grasped across x (angle 0) at (149.5, 99.5)
    return h


def make_dataset(root: Path) -> Path:
    """Two scenes with the same images: scene 0 labels the box top good, scene 1 bad; the
    floor is labelled bad, a ring at the box's rim unlabelled. Grasps: at the box centre,
    good at angle 0 and bad at 90 degrees."""
    split = root / "test"
    K = np.array([[FX, 0, CX], [0, FX, CY], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = CAMERA_Z
    color, depth = top_down_view(True)
    bg_color, bg_depth = top_down_view(False)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    inner = (np.abs(u - CX) <= INNER) & (np.abs(v - CY) <= INNER)
    rim = (np.abs(u - CX) <= 16) & (np.abs(v - CY) <= 16) & ~inner
    for scene, verdict in (("000000", 128), ("000001", 0)):
        label = np.zeros((H, W), np.uint8)
        label[inner] = verdict
        label[rim] = 255
        write_view(split, f"{scene}-0", color, depth, bg_color, bg_depth, K, T, label)
        write_json(split / "scene" / f"{scene}.json", {"format": FORMAT, "scene": scene, "heightmap": GRID,
                                                       "views": [{"sample": f"{scene}-0", "camera": "top"}],
                                                       "suction_trials": [{}, {}]})
        write_json(split / "grasp-label" / f"{scene}.json", {"format": FORMAT, "scene": scene, "grasps": [
            {"pixel": [149, 99], "angle": 0.0, "width": 0.11, "good": True},
            {"pixel": [149, 99], "angle": math.pi / 2, "width": 0.11, "good": False}]})
        h = np.round(heightmap_box() * 10000).astype(np.uint16)
        (split / "heightmap-depth").mkdir(parents=True, exist_ok=True)
        (split / "heightmap-color").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(split / "heightmap-depth" / f"{scene}.png"), h)
        cv2.imwrite(str(split / "heightmap-color" / f"{scene}.png"), np.zeros((200, 300, 3), np.uint8))
    (split / "scenes.txt").write_text("000000\n000001\n")
    return split


@pytest.fixture
def hand_made(tmp_path) -> Path:
    make_dataset(tmp_path)
    return tmp_path


def test_counts_match_the_hand_check(hand_made):
    ev = evaluate_split(hand_made, "test")
    assert (ev.scenes, ev.views, ev.suction_trials) == (2, 2, 4)
    dense = ev.suction[DENSE]
    # The map is non-zero on the box top only (676 pixels, under 1 % of 76800): top 1 %, 5 %
    # and 10 % take all of it; the 20 x 20 labelled pixels count, good in scene 0, bad in 1.
    for sel in ("top 1%", "top 5%", "top 10%"):
        assert (dense[sel].tp, dense[sel].fp) == (400, 400)
    assert dense["top-1"].tp == dense["top-1"].fp >= 1  # the maximum is inside the labelled square
    ranked = ev.suction[RANKED]
    for sel in ("top-1", "top 1%", "top 5%", "top 10%"):  # a handful of proposals: the best one each time
        assert (ranked[sel].tp, ranked[sel].fp) == (1, 1)
    # Grasps: the best grasp is across the box's 4 cm side at its centre, the good label;
    # spaced proposals are 10 cells apart, so only the first is within 4 cells of a label.
    for sel in ("top-1", "top 1%", "top 5%", "top 10%"):
        assert (ev.grasp[RANKED][sel].tp, ev.grasp[RANKED][sel].fp) == (2, 0)
    assert ev.grasp[DENSE]["top-1"].tp >= 2 and ev.grasp[DENSE]["top-1"].fp == 0
    assert ev.grasp_labels == {"good": 2, "bad": 2}
    assert ev.suction_pixels == {"good": 400, "bad": 400 + 2 * (W * H - 32 * 32)}


def test_the_command_prints_and_writes_the_table(hand_made, tmp_path, capsys):
    out = tmp_path / "table"
    assert main(["eval", "affordances", "--data", str(hand_made), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "table.md").read_text()
    assert "| geometric baseline, dense map | " in printed and "| Suction top-1 |" in printed
    assert "| geometric baseline, proposals | 50.0 | 50.0 | 50.0 | 50.0 | 100.0 | 100.0 | 100.0 | 100.0 |" in printed
    table = json.loads((out / "table.json").read_text())
    assert table["geometric baseline, dense map"]["suction"]["top 5%"] == 0.5
    counts = json.loads((out / "counts.json").read_text())
    assert counts["counts"]["geometric baseline, dense map"]["suction"]["top 5%"] == {"tp": 400, "fp": 400,
                                                                                       "precision": 0.5}


def test_a_missing_file_is_named(hand_made, capsys):
    (hand_made / "test" / "label" / "000001-0.png").unlink()
    assert main(["eval", "affordances", "--data", str(hand_made), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "incomplete data set" in err and "missing label/000001-0.png" in err and err.count("\n") == 1


def test_a_missing_folder_or_split_is_named(hand_made):
    for f in (hand_made / "test" / "heightmap-depth").iterdir():
        f.unlink()
    (hand_made / "test" / "heightmap-depth").rmdir()
    with pytest.raises(FileNotFoundError, match=r"no folder heightmap-depth/.*missing heightmap-depth/000000.png"):
        check_split(hand_made, "test")
    with pytest.raises(FileNotFoundError, match=r"no split folder 'train' \(splits here: \['test'\]\)"):
        check_split(hand_made, "train")
    (hand_made / "test" / "scenes.txt").unlink()
    with pytest.raises(FileNotFoundError, match="missing scenes.txt"):
        check_split(hand_made, "test")


def test_datagen_then_eval_end_to_end(tmp_path, capsys):
    data = tmp_path / "data"
    argv = ["sim", "datagen", "--out", str(data), "--split", "test", "--scenes", "1", "--objects", "3",
            "--suction-trials", "5", "--grasp-trials", "2", "--grasp-candidate-trials", "2"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "datagen test/000000: 3 objects" in err and "[1/1]" in err and "datagen: 1 scenes in" in err
    for name in ("heightmap-color/000000.png", "heightmap-depth/000000.png", "grasp-label/000000.json",
                 "label/000000-1.png"):
        assert (data / "test" / name).is_file(), name
    assert main(argv) == 2  # the split is there: not replaced without --overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["eval", "affordances", "--data", str(data), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "test: 1 scenes, 2 views;" in out and "4 grasp attempts" in out
    grasps = json.loads((data / "test" / "grasp-label" / "000000.json").read_text())["grasps"]
    assert [g.get("sampler", "uniform") for g in grasps] == ["uniform"] * 2 + ["candidate"] * 2
    assert json.loads((data / "dataset.json").read_text())["splits"]["test"]["config"]["grasp_candidate_trials"] == 2
