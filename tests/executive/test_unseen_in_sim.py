"""Objects that move while the tree is not looking, on the sim cell: the tracker follows
them by the scales (trees.checks.share_out_loss, trees.checks.account_arrival).

The test moves objects between the tree's placements, as a neighbour's lift or a pile
across a wall does in a real cell; the tree sees only its cameras and scales.
"""
from __future__ import annotations

import pytest

import hal.backends.sim as sim_backend
from blob_world import blob_deployment
from executive.config import DEFAULT_DEPLOYMENT, load_deployment
from executive.control import RunControl
from executive.runner import RunOptions, run_task
from executive.trace.model import load_trace

IN_BIN_B = (0.2, -0.55, 0.15)
IN_BIN_A = (0.2, 0.55, 0.15)
OUTSIDE = (0.0, 0.85, 0.05)  # on the floor beyond bin-a's outer wall: in no container


@pytest.fixture
def worlds(monkeypatch):
    """The sim worlds the run builds, for the test to move objects in."""
    made = []

    class Recorded(sim_backend.SimWorld):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(sim_backend, "SimWorld", Recorded)
    return made


class MoveAfterPlacements(RunControl):
    """After the n-th placement (`moves`: n -> [(object chooser, position)]), moves objects
    once the tree has weighed the destination, before its next capture."""

    def __init__(self, run_dir, worlds, moves):
        super().__init__(run_dir)
        self.worlds, self.moves, self.placed, self.due = worlds, moves, 0, []
        self.moved: dict[str, tuple] = {}

    def observe(self, kind, data):
        if kind == "place":
            self.placed += 1
            self.due.extend(self.moves.get(self.placed, []))

    def poll(self):
        world = self.worlds[-1]
        while self.due:
            choose, position = self.due.pop(0)
            name = choose(world, self.moved)
            world.set_pose(name, position)
            self.moved[name] = position
        return super().poll()


def in_tote(index):
    return lambda world, moved: sorted(n for n in world.contents("tote") if n not in moved)[index]


def moved_out(world, moved):
    return next(n for n, where in moved.items() if where == OUTSIDE)


def test_objects_gone_from_the_tote_to_a_bin_and_the_floor_and_later_into_a_bin_are_tracked(tmp_path, worlds):
    """After the first placement one object in the tote falls into bin-b and another to the
    floor at once: the tote's scale loses both, bin-b's gains one. One entry goes to bin-b,
    the other leaves for no location (kept as unplaced). After the second placement the one
    on the floor is put into bin-a (it slid over a wall): bin-a's scale reads it at its next
    placement, and the tracker lists it there. The run ends with the tracker equal to the
    simulator; before, both entries left for no location and bin-b held one more than listed."""
    deployment = load_deployment(blob_deployment(DEFAULT_DEPLOYMENT, tmp_path))
    run_dir = tmp_path / "runs" / "moved"
    control = MoveAfterPlacements(run_dir, worlds, {
        1: [(in_tote(0), IN_BIN_B), (in_tote(0), OUTSIDE)],
        2: [(moved_out, IN_BIN_A)],
    })
    summary = run_task(deployment, RunOptions(seed=3, objects=6, runs_dir=tmp_path / "runs", run_id="moved",
                                              control=control), lambda line: None)
    assert len(control.moved) == 2
    assert summary["status"] == "finished: source is empty"
    assert summary["objects_stowed"] == 6
    assert summary["state_matches_truth"] is True, summary
    unseen = [e for e in load_trace(run_dir / "trace.jsonl").events if e["type"] == "unseen_change"]
    split = [e for e in unseen if e["location"] == "tote" and e.get("found_in") == ["bin-b", None]]
    found = [e for e in unseen if e["location"] == "bin-a" and e.get("other") == "tote"]
    assert len(split) == 1 and len(found) == 1, unseen
