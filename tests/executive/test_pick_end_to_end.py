"""The pick task end to end in the pybullet cell: ordered items from the storage bins into boxes."""
import json
from pathlib import Path

import pytest

from executive.config import load_deployment
from executive.runner import RunOptions, run_task
from executive.task_files import TaskFileError, load_pick_task

from blob_world import blob_deployment, blob_text

PICK_DEPLOYMENT = Path(__file__).resolve().parents[2] / "deployments" / "sim-pick.toml"


def deployment(tmp_path, per_bin: int):
    """The pick deployment in the blob world (blob_world.py), `per_bin` objects in each bin."""
    text = blob_text(PICK_DEPLOYMENT.read_text()).replace("fill = { bin-a = 10, bin-b = 10 }",
                                               f"fill = {{ bin-a = {per_bin}, bin-b = {per_bin} }}")
    path = tmp_path / "pick.toml"
    path.write_text(text)
    return load_deployment(path)


def pick(tmp_path, dep, run_id, **options):
    return run_task(dep, RunOptions(task="pick", runs_dir=tmp_path, run_id=run_id, **options), lambda line: None)


def test_a_small_order_is_fulfilled_and_the_final_locations_are_written(tmp_path):
    dep = deployment(tmp_path, 4)
    summary = pick(tmp_path, dep, "a", seed=5, order_items=2)
    assert summary["status"].startswith("finished: order fulfilled")
    assert summary["order"]["delivered"] == 2 == summary["order"]["delivered_truth"] and summary["order"]["remaining"] == []
    assert summary["state_matches_truth"] is True
    task = load_pick_task(tmp_path / "a" / "task")  # the drawn task, replayable from its files
    final = json.loads((tmp_path / "a" / "item_location_file.json").read_text())
    boxed = {item for box in final["boxes"] for item in box["contents"]}
    assert {item for order in task.orders for item in order.contents} <= boxed
    # every object is somewhere: the bins and boxes hold all 8
    assert sum(len(b["contents"]) for b in final["bins"]) + len(boxed) == 8

    again = pick(tmp_path, dep, "b", seed=5, task_file=tmp_path / "a" / "task")
    assert again["order"]["delivered"] == 2 and again["attempts"] == summary["attempts"]


def test_a_task_file_that_disagrees_with_the_simulator_is_refused_before_anything_moves(tmp_path):
    dep = deployment(tmp_path, 3)
    pick(tmp_path, dep, "a", seed=5, order_items=2)
    files = tmp_path / "a" / "task"
    locations = json.loads((files / "item_location_file.json").read_text())
    moved = locations["bins"][0]["contents"].pop()
    locations["bins"][1]["contents"].append(moved)
    (files / "item_location_file.json").write_text(json.dumps(locations))
    with pytest.raises(TaskFileError, match="the simulator's bin-a holds"):
        pick(tmp_path, dep, "b", seed=5, task_file=files)
    assert not (tmp_path / "b" / "summary.json").exists() or \
        json.loads((tmp_path / "b" / "summary.json").read_text())["attempts_total"] == 0


@pytest.mark.slow
def test_acceptance_an_order_of_five_from_bins_of_ten(tmp_path):
    summary = pick(tmp_path, load_deployment(blob_deployment(PICK_DEPLOYMENT, tmp_path)), "acc", order_items=5)
    assert summary["objects_total"] == 20
    assert summary["order"]["delivered"] == 5 == summary["order"]["delivered_truth"]
    assert summary["state_matches_truth"] is True
