"""`pickfirst eval affordances --physical`: each method's picks tried in the rebuilt scenes."""
from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from executive.cli import main
from executive.physical_trials import (GRASP_BASELINE, SUCTION_BASELINE, SUCTION_RESCORED, _config, _try_grasp,
                                       _try_suction, physical_trials)
from perception.dataset import check_split, fuse_scene_heightmap, read_scene
from perception.grasp import grasp_affordance, grasp_proposals
from sim.datagen.config import SceneJob
from sim.datagen.scene import build_scene


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("physical") / "data"
    assert main(["sim", "datagen", "--out", str(root), "--split", "test", "--scenes", "1", "--seed", "5",
                 "--objects", "4", "--suction-trials", "4", "--grasp-trials", "2", "--seal-stride", "0",
                 "--quiet"]) == 0
    return root


def test_every_method_has_its_top1_and_topk_tried(data, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["eval", "affordances", "--data", str(data), "--physical", "--top", "3", "--out", str(out),
                 "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "Physical trials (1 scenes, 2 views" in text and "| grasp baseline |" in text
    result = json.loads((out / "physical.json").read_text())
    assert result["k"] == 3 and result["views"] == 2
    for method in (SUCTION_BASELINE, SUCTION_RESCORED):
        row = result["suction"][method]
        assert row["top1"]["tried"] == 2  # one pick per view
        assert 2 < row["top3"]["tried"] <= 6 and 0 <= row["top3"]["good"] <= row["top3"]["tried"]
    grasp = result["grasp"][GRASP_BASELINE]
    assert grasp["top1"]["tried"] == 1 and 1 <= grasp["top3"]["tried"] <= 3
    # Four objects lying in the bin: the baseline's best suction spots do lift something.
    assert result["suction"][SUCTION_BASELINE]["top3"]["good"] >= 1


def test_picks_on_the_bin_fail_and_a_good_grasp_holds(data):
    folder, (scene_id,) = check_split(data, "test")
    info = read_scene(folder, scene_id)
    seed = json.loads(info.path.read_text())["seed"]
    scene = build_scene(SceneJob(str(data), "test", 0, seed, _config(data, "test")))
    try:
        heightmap = fuse_scene_heightmap(folder, info)
        best = grasp_proposals(grasp_affordance(heightmap), max_proposals=3, include_flush=False)
        verdicts = [_try_grasp(scene, heightmap, g, 0.11) for g in best]
        assert any(verdicts)
        # The same grasp over the empty corner of the bin closes on nothing.
        empty = np.argwhere(heightmap.height == 0)
        row, col = empty[np.argmax(empty.sum(axis=1))]  # the far corner, nothing near it
        x = heightmap.bounds.x[0] + (col + 0.5) * heightmap.resolution
        y = heightmap.bounds.y[0] + (row + 0.5) * heightmap.resolution
        far = dataclasses.replace(best[0], pixel=(int(col), int(row)),
                                  position=np.array([x, y, heightmap.bounds.z[0]]))
        assert _try_grasp(scene, heightmap, far, 0.11) is False
        # A suction spot whose pixel shows the bin fails without a try.
        seg = scene.captures[0].segmentation
        v, u = np.argwhere(~np.isin(seg, list(scene.object_bodies())))[0]
        spot = type("Spot", (), {"pixel": (int(u), int(v)), "position": np.zeros(3), "normal": np.array([0, 0, 1.0])})
        assert _try_suction(scene, seg, spot) is False
    finally:
        scene.close()


def test_a_scene_that_does_not_rebuild_as_saved_is_refused(data, tmp_path):
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    folder, (scene_id,) = check_split(copy, "test")
    sample = read_scene(folder, scene_id).samples[0]
    path = folder / "depth-input" / f"{sample}.png"
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    depth[depth > 0] += 50  # 5 mm further everywhere
    cv2.imwrite(str(path), depth)
    with pytest.raises(ValueError, match=r"differs from the saved views by up to 5\.\d mm"):
        physical_trials(copy, "test", k=1)
