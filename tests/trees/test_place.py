"""Placing against a scripted cell: what the state tracker is told is what the scales and
the recognition support (issue: a reactive tree, item 4)."""
from types import SimpleNamespace

import py_trees
import pytest
from py_trees.common import Status

from executive.state import StateTracker
from hal.interfaces import Scale
from hal.types import ScaleReading
from perception.types import RecognitionResult
from trees.place import PlaceInStorage
from ticking import run_to_end


class BinScale(Scale):
    """Under bin-a: reads `before` grams while the cup holds, `before + arrives` once it has
    let go (the object landed there)."""

    def __init__(self, suction, arrives, before=0.0):
        super().__init__("bin_a_scale")
        self.suction, self.arrives, self.before = suction, arrives, before

    def _reading(self):
        return ScaleReading(self.before + (0.0 if self.suction.is_on else self.arrives), True, 0.0)

    def _tare(self):
        pass

    def _zero(self):
        pass


@pytest.fixture
def placing(scripted):
    def make(recognition, arrives_g, tote=("unknown", "unknown"), tote_now_g=800.0,
             masses=(("cup", 0.2), ("mug", 0.35)), bin_a=(), bin_a_noted_g=None, bin_a_before_g=0.0,
             unplaced=()):
        task, events = scripted(good_spots=((0.6, 0.0),), tote_grams=tote_now_g)
        scale = BinScale(task.cell.suction, arrives_g, bin_a_before_g)
        scale.configure()
        scale.activate()
        task.cell.devices["bin_a_scale"] = scale
        task.cell.locations["bin-a"].scale = "bin_a_scale"
        task.masses = dict(masses)
        task.state = StateTracker.for_locations(task.cell.locations, {"tote": list(tote), "bin-a": list(bin_a)},
                                                task.masses)
        if bin_a_noted_g is not None:  # bin-a's reading after its last placement
            task.state.note_reading("bin-a", bin_a_noted_g / 1000.0)
        for entries, kg in unplaced:  # what left the tote earlier for no location the scales could name
            task.state.note_unplaced(entries, kg, "tote")
        task.recognizer = SimpleNamespace(temperature=0.05)
        py_trees.blackboard.Blackboard.clear()
        writer = py_trees.blackboard.Client(name="test")
        for key, value in (("recognition", recognition), ("source_grams_before", 1000.0)):
            writer.register_key(key=f"/task/{key}", access=py_trees.common.Access.WRITE)
            writer.set(f"/task/{key}", value)
        task.cell.suction.on()  # at home, over a good spot: holding
        place = PlaceInStorage()
        place.setup(task=task)
        assert run_to_end(place, task)[0] is Status.SUCCESS
        return task, events, place

    return make


def seen(name, confidence, measured=0.2, distances=None):
    return RecognitionResult(name, confidence, [(name, confidence)], distances or {"cup": 0.10, "mug": 0.11},
                             measured)


def kinds(events):
    return [k for k, _ in events]


def test_a_sure_recognition_is_tracked_by_name(placing):
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["cup"]}
    assert dict(events)["place"]["tracked_as"] == "cup" and "identified" not in kinds(events)


def test_an_unsure_recognition_is_named_by_the_destinations_gain_when_that_is_sure(placing):
    """Unsure between look-alikes, unweighed (the source scale timed out): the 350 g the bin
    gained names the mug."""
    task, events, _ = placing(seen("cup", 0.5, measured=None), arrives_g=350.0)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["mug"]}
    assert dict(events)["identified"] == {"bin": "bin-a", "was": "unknown", "name": "mug",
                                          "confidence": pytest.approx(1.0, abs=1e-3), "by": "destination scale"}


def test_an_unsure_recognition_the_gain_cannot_settle_is_tracked_as_unidentified(placing):
    task, events, _ = placing(seen("cup", 0.5), arrives_g=202.0, masses=(("cup", 0.2), ("mug", 0.204)))
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["unknown"]}
    assert dict(events)["place"]["tracked_as"] == "unknown"


def test_a_pick_source_listing_names_loses_the_best_guess_even_when_unsure(placing):
    task, events, _ = placing(seen("cup", 0.5), arrives_g=202.0, tote=("cup", "mug"),
                              masses=(("cup", 0.2), ("mug", 0.204)))
    assert task.state.snapshot() == {"tote": ["mug"], "bin-a": ["cup"]}


def test_an_unsure_object_from_a_source_listing_nothing_is_tracked_as_unidentified(placing):
    """The tracker thought the tote empty (a rider's weight counted as gone came back), so
    no listed name obliges the object to be the best guess: a look-alike of the same weight
    that is not in the cell (fault-mix seed 24242: the wine glass as the mesh cup)."""
    task, events, _ = placing(seen("cup", 0.5), arrives_g=202.0, tote=(),
                              masses=(("cup", 0.2), ("mug", 0.204)))
    assert task.state.snapshot() == {"tote": [], "bin-a": ["unknown"]}
    assert dict(events)["place"]["tracked_as"] == "unknown"


def test_an_object_the_destination_never_gained_is_tracked_where_the_scales_put_it(placing):
    """Released over bin-a, it slid back into the tote: bin-a gained nothing and the tote is
    back at its weight before the pick."""
    task, events, place = placing(seen("cup", 0.9), arrives_g=0.0, tote_now_g=1000.0)
    assert task.state.snapshot() == {"tote": ["unknown", "unknown"], "bin-a": []}  # named afresh at its next pick
    assert dict(events)["not_placed"] == {"bin": "bin-a", "item": "cup", "found_in": "tote"}
    assert "did not stay in bin-a: back in tote" in place.feedback_message
    task, events, place = placing(seen("cup", 0.9), arrives_g=0.0, tote_now_g=800.0)  # nor in the tote
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": []}
    assert dict(events)["not_placed"]["found_in"] is None
    task, events, place = placing(seen("cup", 0.9), arrives_g=0.0, tote_now_g=1000.0, tote=("cup", "mug"))
    assert task.state.snapshot() == {"tote": ["cup", "mug"], "bin-a": []}  # a source listing names gets the name back


def test_a_name_the_destinations_gain_contradicts_is_decided_again_by_that_weight(placing):
    """Sure by sight, with a bad source weight (the object still leaned on the tote): the
    350 g the bin gained is the mug's, not the cup's 200 g."""
    task, events, _ = placing(seen("cup", 0.9, measured=-0.002), arrives_g=350.0)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["mug"]}
    assert dict(events)["identified"]["was"] == "cup"
    task, events, _ = placing(seen("cup", 0.9), arrives_g=210.0)  # within policy.recheck_gain_kg: kept
    assert task.state.snapshot()["bin-a"] == ["cup"] and "identified" not in kinds(events)


def test_a_source_that_lost_more_than_arrived_had_another_object_leave_it(placing):
    """The tote lost 550 g while the mug (350 g) was picked, and bin-a gained the mug's
    350 g: another object (the cup, swept over the wall by the carried mug) left the tote
    and is in no bin; the tote lists one object fewer."""
    task, events, _ = placing(seen("mug", 0.9, measured=0.55), arrives_g=350.0,
                              tote=("unknown", "unknown", "unknown"))
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["mug"]}
    assert dict(events)["unseen_change"] == {"location": "tote", "change_g": -200.0, "item": "unknown"}
    task, events, _ = placing(seen("mug", 0.9, measured=0.36), arrives_g=350.0)  # scale noise: nothing else left
    assert "unseen_change" not in kinds(events) and task.state.snapshot()["tote"] == ["unknown"]


def test_the_planner_is_told_how_high_the_drop_touched(placing):
    """The next drop goes to the lowest pile: the planner must know where this one touched."""
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0)
    for _ in range(5):  # the bin's other five drop points, each lower than the first drop touched
        task.planner.note_pile_top("bin-a", task.planner.place_index("bin-a"), -1.0)
    assert task.planner.place_index("bin-a") != 0  # drop point 0 is known, and higher


def test_what_left_the_destination_since_its_last_placement_leaves_the_tracker(placing):
    """bin-a read 360 g after its last placement (the binder) and reads nothing now: the
    binder slid over its wall meanwhile. It leaves the tracker before the cup is placed."""
    masses = (("cup", 0.2), ("mug", 0.35), ("binder", 0.36))
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0, masses=masses, bin_a=("binder",),
                              bin_a_noted_g=360.0)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["cup"]}
    assert kinds(events).count("unseen_change") == 1
    assert dict(events)["unseen_change"] == {"location": "bin-a", "change_g": -360.0, "item": "binder"}
    assert task.state.weighed["bin-a"] == pytest.approx(0.2)  # what the next placement is checked against
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0, masses=masses, bin_a=("binder",))
    assert task.state.snapshot()["bin-a"] == ["binder", "cup"]  # never weighed before: nothing to compare
    assert "unseen_change" not in kinds(events)


def test_what_left_the_source_with_the_object_and_fell_into_the_destination_is_tracked_there(placing):
    """The tote lost 550 g while the mug was picked; bin-a, which holds an unidentified
    object weighed at 100 g, gained the mug's 350 g at the placement and had gained 200 g
    since its last placement before the mug was let go: the cup came along and fell into
    bin-a on the way. It is tracked there, not lost (bin-a's expected weight is unknown, so
    only its readings can say so)."""
    task, events, _ = placing(seen("mug", 0.9, measured=0.55), arrives_g=350.0,
                              tote=("unknown", "unknown", "unknown"), bin_a=("unknown",), bin_a_noted_g=100.0,
                              bin_a_before_g=300.0)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["mug", "unknown", "unknown"]}
    assert kinds(events).count("unseen_change") == 1
    assert dict(events)["unseen_change"] == {"location": "tote", "change_g": -200.0, "item": "unknown",
                                             "other": "bin-a"}


def test_from_above_travel_height_the_object_goes_across_at_that_height_then_down_guarded(placing):
    """From the recognition station (here home, 0.55 m up) the held object crosses to the
    bin at the height it is at and goes down from there by the guarded descent, which
    stops where it first touches: a cloth hanging 26 cm below the cup was dragged through
    the tote's pile at travel height."""
    task, _, _ = placing(seen("cup", 0.9), arrives_g=200.0)
    log = task.cell.arm.log
    (kind0, (x0, y0, z0)), (kind1, (x1, y1, z1)) = log[0], log[1]
    assert kind0 == "move_to" and z0 == pytest.approx(0.55)  # across, high
    assert task.cell.locations["bin-a"].center[1] - 0.2 <= y0  # over bin-a
    assert kind1 == "guarded_move" and (x1, y1) == pytest.approx((x0, y0)) and z1 < 0.1  # then down, guarded


def test_a_name_the_destinations_gain_refutes_without_naming_another_is_tracked_as_unidentified(placing):
    """Named the cup (200 g) by a spoiled source weight; the bin gained 352 g, between the
    mug (350 g) and the jar (354 g): the entry says unidentified, not the refuted cup."""
    masses = (("cup", 0.2), ("mug", 0.35), ("jar", 0.354))
    distances = {"cup": 0.10, "mug": 0.11, "jar": 0.11}
    task, events, _ = placing(seen("cup", 0.9, distances=distances), arrives_g=352.0, masses=masses)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["unknown"]}
    assert dict(events)["unidentified"] == {"bin": "bin-a", "was": "cup", "gained_kg": 0.352,
                                            "expected_kg": 0.2, "by": "destination scale"}
    task, events, _ = placing(seen("cup", 0.9, distances=distances), arrives_g=352.0, masses=masses,
                              tote=("cup", "mug", "jar"))  # a pick's source lists names: the entry keeps one
    assert task.state.snapshot()["bin-a"] == ["cup"] and "unidentified" not in kinds(events)


def test_a_name_the_gain_is_off_from_but_still_settles_stays(placing):
    """25 g more than the cup's 200 g (something light fell in with it), and the mug is
    350 g: the gain still names the cup surely, so the entry keeps its name."""
    task, events, _ = placing(seen("cup", 0.9), arrives_g=225.0)
    assert task.state.snapshot()["bin-a"] == ["cup"]
    assert "unidentified" not in kinds(events) and "identified" not in kinds(events)


def test_what_left_the_tote_for_no_bin_and_later_came_into_the_destination_is_listed_there(placing):
    """An unidentified object left the tote for no bin any scale named then (it lay across
    the wall between them, fault-mix seed 29494's pie plates); bin-a, weighed at 100 g after
    its last placement, reads 204 g before the cup is placed: it has slid in since. It is
    listed in bin-a, no longer unplaced."""
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0, tote=("unknown",) * 3, bin_a=("unknown",),
                              bin_a_noted_g=100.0, bin_a_before_g=204.0, unplaced=[(["unknown"], 0.104)])
    assert task.state.snapshot() == {"tote": ["unknown", "unknown"], "bin-a": ["cup", "unknown", "unknown"]}
    assert dict(events)["unseen_change"] == {"location": "bin-a", "change_g": 104.0, "item": "unknown",
                                             "other": "tote"}
    assert task.state.unplaced == [] and task.state.arrivals == []


def test_a_gain_of_the_destination_nothing_explains_is_kept_for_a_later_loss(placing):
    """The same 104 g gain with nothing unplaced (the tote, where it came from, is weighed
    only at the next capture): nothing is listed for it yet, and the gain is kept as an
    arrival for that capture's loss to find (`trees.checks.share_out_loss`)."""
    task, events, _ = placing(seen("cup", 0.9), arrives_g=200.0, tote=("unknown",) * 3, bin_a=("unknown",),
                              bin_a_noted_g=100.0, bin_a_before_g=204.0, unplaced=[(["unknown"], 0.3)])
    assert task.state.snapshot()["bin-a"] == ["cup", "unknown"]
    assert "unseen_change" not in kinds(events)
    assert [(a.location, round(a.kg, 3)) for a in task.state.arrivals] == [("bin-a", 0.104)]
    assert len(task.state.unplaced) == 1  # 300 g is not what came in
