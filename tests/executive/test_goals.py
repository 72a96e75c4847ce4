"""Task goals: where to pick from, where things go, when a task is done (from the state tracker)."""
from executive.clock import ManualClock
from executive.config import PlannerConfig
from executive.goals import PickGoal, StowGoal, candidates_in
from executive.planner import Planner
from executive.state import UNKNOWN, StateTracker

LOCATIONS = ["tote", "bin-a", "bin-b", "box-1", "box-2"]


def pick_goal(contents, targets):
    state = StateTracker.for_locations(LOCATIONS, contents)
    return PickGoal(targets, ["bin-a", "bin-b"], Planner(PlannerConfig(), ManualClock()), state), state


def test_pick_goes_to_the_bin_with_the_most_wanted_items_and_ends_when_all_are_boxed():
    goal, state = pick_goal({"bin-a": ["a1", "a2"], "bin-b": ["b1", "b2", "b3"]},
                            {"a1": "box-1", "b1": "box-1", "b2": "box-2"})
    assert goal.next_source() == "bin-b" and goal.wanted_in("bin-b") == ["b1", "b2"]
    assert goal.destination("b1", "bin-b") == "box-1" and goal.destination("b2", "bin-b") == "box-2"
    state.move("b1", "bin-b", "box-1")
    state.move("b2", "bin-b", "box-2")
    assert goal.next_source() == "bin-a" and goal.finished() is None
    state.move("a1", "bin-a", "box-1")
    assert goal.remaining() == {} and goal.finished().startswith("order fulfilled: 3 items")


def test_a_non_target_goes_back_into_a_bin_without_wanted_items():
    goal, _ = pick_goal({"bin-a": ["a1", "a2"], "bin-b": ["b1"]}, {"a1": "box-1"})
    assert goal.destination("a2", "bin-a") == "bin-b"  # out of the way of the next try
    assert goal.destination(None, "bin-a") == "bin-b"  # an unknown object too
    goal, _ = pick_goal({"bin-a": ["a1"], "bin-b": ["b1", "b2"]}, {"a1": "box-1", "b1": "box-2"})
    assert goal.destination("b2", "bin-b") == "bin-a"  # every bin has wanted items: any other bin


def test_pick_says_so_when_no_bin_holds_what_is_left():
    goal, state = pick_goal({"bin-a": ["a1"], "bin-b": []}, {"a1": "box-1"})
    state.move("a1", "bin-a", "tote")  # somewhere the task does not pick from
    assert goal.next_source() is None and "no storage bin holds" in goal.finished()


def test_recognition_candidates_are_what_the_location_holds_unless_it_holds_unknowns():
    state = StateTracker.for_locations(LOCATIONS, {"bin-a": ["x", "y", "x"], "tote": [UNKNOWN, "z"]})
    assert candidates_in(state, "bin-a") == ["x", "y"]
    assert candidates_in(state, "tote") is None
    stow = StowGoal("tote", ["bin-a", "bin-b"], Planner(PlannerConfig(), ManualClock()), state)
    assert stow.next_source() == "tote" and stow.finished() is None and stow.wanted_in("tote") == []
    assert stow.destination("z", "tote") == "bin-a"
