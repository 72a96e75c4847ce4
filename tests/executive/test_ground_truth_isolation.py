"""The simulator's ground truth scores a run; no behaviour of the tree can reach it."""
import traceback
from pathlib import Path

from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from executive.runner import RunOptions, run_task
from hal.interfaces import GroundTruth
from hal.backends.sim import SimGroundTruth

TREES = str(Path(__file__).resolve().parents[2] / "trees")


def test_no_behaviour_holds_or_calls_the_ground_truth(tmp_path, monkeypatch):
    calls_from_trees: list[str] = []
    cells_given: list = []

    def watch(method):
        original = getattr(SimGroundTruth, method)

        def wrapped(self, *args, **kwargs):
            caller = traceback.extract_stack()[-2].filename  # who called the truth device
            if caller.startswith(TREES):  # (the runner scoring a recognition event is not the tree)
                calls_from_trees.append(method)
            return original(self, *args, **kwargs)
        monkeypatch.setattr(SimGroundTruth, method, wrapped)

    # what the simulator knows; its clock (`sim_time`) reaches the tree only as the run's
    # clock, which the runner injects, as a real cell's wall clock
    for method in ("held_object", "last_picked", "contents"):
        watch(method)

    import trees.base as base
    original_setup = base.TaskBehaviour.setup

    def setup(self, **kwargs):
        cells_given.append(kwargs["task"].cell)
        return original_setup(self, **kwargs)
    monkeypatch.setattr(base.TaskBehaviour, "setup", setup)

    summary = run_task(load_deployment(DEFAULT_DEPLOYMENT),
                       RunOptions(seed=3, objects=2, runs_dir=tmp_path, run_id="gt"), lambda line: None)
    assert summary["attempts_total"] >= 1 and summary["state_matches_truth"] is not None  # the runner scored it
    assert cells_given, "the tree's behaviours were set up with the task"
    for cell in cells_given:
        assert cell.ground_truth is None
        assert not [d for d in cell.devices.values() if isinstance(d, GroundTruth)]
    assert calls_from_trees == []
