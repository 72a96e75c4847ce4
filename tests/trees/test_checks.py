"""Transfer checks against a scripted cell: a drop is noticed, a double pick goes back."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive.state import StateTracker
from hal.errors import DeviceTimeout
from perception.types import RecognitionResult
from trees.base import TaskBehaviour
from trees.checks import SinglePick, StillHolding, reconcile_source
from trees.conditions import SourceEmpty
from ticking import run_to_end


@pytest.fixture
def cell_with_scale(scripted):
    def make(grams_now, good_spots=((0.6, 0.0),)):
        task, events = scripted(good_spots=good_spots, tote_grams=grams_now)
        task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["cup"]}, {"cup": 0.2})
        py_trees.blackboard.Blackboard.clear()
        return task, events
    return make


def write(**values):
    writer = py_trees.blackboard.Client(name="test")
    for key, value in values.items():
        writer.register_key(key=f"/task/{key}", access=py_trees.common.Access.WRITE)
        writer.set(f"/task/{key}", value)


def scale_under_bin_a(task, grams):
    """A scale under bin-a reading `grams`."""
    scale = type(task.cell.scale_of("tote"))(grams)
    scale.name = "bin_a_scale"
    scale.configure()
    scale.activate()
    task.cell.devices["bin_a_scale"] = scale
    task.cell.locations["bin-a"].scale = "bin_a_scale"


def tick(behaviour, task):
    behaviour.setup(task=task)
    return run_to_end(behaviour, task)[0]


def test_still_holding_passes_while_sealed(cell_with_scale):
    task, events = cell_with_scale(800.0)
    task.cell.suction.on()  # at home, over a good spot
    write(source_grams_before=1000.0)
    assert tick(StillHolding(), task) is Status.SUCCESS and events == []


def test_a_drop_back_into_the_source_is_noticed_and_the_source_marked_touched(cell_with_scale):
    task, events = cell_with_scale(1000.0, good_spots=())  # the cup is not held: vacuum lost
    write(source_grams_before=1000.0)
    check = StillHolding()
    assert tick(check, task) is Status.FAILURE
    assert events == [("dropped", {"back_in_source": True, "name": None})]
    assert "fell back into the source" in check.feedback_message
    assert "tote" in task.state.touched and task.state.snapshot()["tote"] == ["cup"]


def test_a_drop_elsewhere_says_so_and_names_the_object_by_weight(cell_with_scale):
    task, events = cell_with_scale(800.0, good_spots=())
    task.masses = {"cup": 0.2, "mug": 0.35}
    write(source_grams_before=1000.0)
    assert tick(StillHolding(), task) is Status.FAILURE
    assert events == [("dropped", {"back_in_source": False, "name": "cup"})]  # 200 g left: the cup
    assert task.state.snapshot()["tote"] == []  # the tracker knows it is in no location now
    task2, events2 = cell_with_scale(750.0, good_spots=())
    task2.masses = {"cup": 0.2, "mug": 0.35}
    write(source_grams_before=1000.0)
    tick(StillHolding(), task2)
    assert events2 == [("dropped", {"back_in_source": False, "name": None})]  # 250 g: no item weighs that
    assert task2.state.snapshot()["tote"] == ["cup"]


def test_a_drop_into_another_bin_is_tracked_there_by_that_bins_scale(cell_with_scale):
    task, events = cell_with_scale(800.0, good_spots=())
    task.masses = {"cup": 0.2, "mug": 0.35}
    scale_under_bin_a(task, 200.0)  # bin-a, empty in the tracker, now weighs the cup
    write(source_grams_before=1000.0)
    check = StillHolding()
    assert tick(check, task) is Status.FAILURE
    assert events == [("dropped", {"back_in_source": False, "name": "cup", "landed_in": "bin-a"})]
    assert task.state.snapshot() == {"tote": [], "bin-a": ["cup"]}
    assert "into bin-a" in check.feedback_message
    assert task.cell.arm.pose().position == task.cell.arm._home_pose().position  # home, out of the cameras' view


def test_a_put_back_that_leaves_the_source_heavier_brought_something_in_from_the_bin_that_lost_it(
        cell_with_scale):
    """What was held is let go over the tote and the tote weighs 356 g more than before the
    pick, while bin-a, which lists the socks, weighs 356 g less: the held object is back, and
    the socks came in with it (pulled off bin-a's pile). They move to the tote; nothing
    moves into bin-a (before, an entry of the tote went to bin-a, whose scale had matched
    the tote's "loss" of -356 g)."""
    task, events = cell_with_scale(1356.0, good_spots=())
    task.masses = {"cup": 0.2, "socks": 0.356, "brick": 0.9}
    scale_under_bin_a(task, 144.0)
    task.state.add("bin-a", "socks")
    task.state.note_reading("bin-a", 0.5)
    write(source_grams_before=1000.0)
    assert tick(StillHolding(), task) is Status.FAILURE
    assert task.state.snapshot() == {"tote": ["cup", "socks"], "bin-a": []}
    assert events == [("unseen_change", {"location": "tote", "change_g": 356.0, "item": "socks", "other": "bin-a"}),
                      ("dropped", {"back_in_source": True, "name": None})]


def test_a_stow_source_that_lists_unidentified_objects_loses_one_to_a_drop_outside(cell_with_scale):
    """A stow's tote lists only how many objects it holds: an object dropped outside every
    bin, named by weight or not, takes one of those entries with it."""
    for grams_now, named in ((800.0, "cup"), (750.0, None)):  # 200 g: the cup; 250 g: no item
        task, events = cell_with_scale(grams_now, good_spots=())
        task.masses = {"cup": 0.2, "mug": 0.35}
        task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "unknown"]},
                                                task.masses)
        write(source_grams_before=1000.0)
        assert tick(StillHolding(), task) is Status.FAILURE
        assert events == [("dropped", {"back_in_source": False, "name": named})]
        assert task.state.snapshot()["tote"] == ["unknown"], named


def test_an_unidentified_drop_into_another_bin_is_tracked_there_as_unidentified(cell_with_scale):
    task, events = cell_with_scale(750.0, good_spots=())  # 250 g left: no item weighs that
    task.masses = {"cup": 0.2, "mug": 0.35}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "unknown"]}, task.masses)
    scale_under_bin_a(task, 250.0)  # bin-a, empty in the tracker, gained the 250 g
    write(source_grams_before=1000.0)
    assert tick(StillHolding(), task) is Status.FAILURE
    assert events == [("dropped", {"back_in_source": False, "name": None, "landed_in": "bin-a"})]
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["unknown"]}


def test_a_drop_into_a_bin_holding_an_unidentified_object_is_judged_by_its_last_reading(cell_with_scale):
    """bin-a holds an object tracked as unknown (no catalog mass): the 200 g it gained over
    its last noted reading is the dropped cup."""
    task, events = cell_with_scale(800.0, good_spots=())
    task.masses = {"cup": 0.2, "mug": 0.35}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["cup"], "bin-a": ["unknown"]}, task.masses)
    task.state.note_reading("bin-a", 0.1)
    scale_under_bin_a(task, 300.0)
    write(source_grams_before=1000.0)
    assert tick(StillHolding(), task) is Status.FAILURE
    assert events == [("dropped", {"back_in_source": False, "name": "cup", "landed_in": "bin-a"})]
    assert task.state.snapshot() == {"tote": [], "bin-a": ["cup", "unknown"]}


def test_a_double_pick_is_put_back_into_the_source(cell_with_scale):
    task, events = cell_with_scale(500.0)
    task.cell.suction.on()
    double = RecognitionResult("cup", 0.9, [("cup", 0.9)], measured_mass=0.5, double_pick=True)
    write(recognition=double)
    check = SinglePick()
    assert tick(check, task) is Status.FAILURE
    assert events[-1][0] == "put_back" and events[-1][1]["reason"] == "double pick"
    moves = [pos for kind, pos in task.cell.arm.log if kind == "move_to"]
    assert np.allclose(moves[-1], (0.0, 0.0, 0.35))  # released over the source's centre
    assert task.cell.suction.calls[-1] == "off"
    assert "put back in tote" in check.feedback_message


def test_what_a_double_pick_pulled_out_and_the_source_scale_misses_is_a_drop(cell_with_scale):
    """Put back, the tote is still 200 g short of its reading before the pick: the cup
    came up with it and fell outside; the tracker is told."""
    task, events = cell_with_scale(800.0)
    task.masses = {"cup": 0.2, "mug": 0.35}
    task.cell.suction.on()
    write(recognition=RecognitionResult("mug", 0.9, [("mug", 0.9)], measured_mass=0.55, double_pick=True),
          source_grams_before=1000.0)
    assert tick(SinglePick(), task) is Status.FAILURE
    assert [k for k, _ in events] == ["put_back", "dropped"]
    assert events[1][1] == {"back_in_source": False, "name": "cup", "where": "when a double pick was put back"}
    assert task.state.snapshot()["tote"] == []


def test_a_single_pick_goes_on(cell_with_scale):
    task, events = cell_with_scale(800.0)
    write(recognition=RecognitionResult("cup", 0.99, measured_mass=0.2))
    assert tick(SinglePick(), task) is Status.SUCCESS and events == []


def test_an_unknown_heavier_than_any_item_is_a_double_pick(cell_with_scale):
    task, events = cell_with_scale(500.0)
    task.masses = {"cup": 0.2, "mug": 0.35}
    task.cell.suction.on()
    write(recognition=RecognitionResult(None, 0.0, [("cup", 0.8), ("mug", 0.2)], measured_mass=0.55))
    assert tick(SinglePick(), task) is Status.FAILURE
    assert events[-1][0] == "put_back" and events[-1][1]["name"] is None
    write(recognition=RecognitionResult(None, 0.0, [("cup", 0.8)], measured_mass=0.36))  # light enough to be one
    assert tick(SinglePick(), task) is Status.SUCCESS


def test_a_capture_with_every_camera_failing_is_one_fault_each_and_fails(cell_with_scale):
    from hal.faults import FaultSpec, inject
    from hal.interfaces import RGBDCamera
    from trees.base import TaskBehaviour

    class Capture(TaskBehaviour):
        def __init__(self, cameras):
            super().__init__("capture")
            self.cameras = cameras

        def step(self):
            yield from self.capture(self.cameras)
            return Status.SUCCESS

    class Camera(RGBDCamera):
        serial = "fake"

        def _capture(self):
            return "frame"

        def _intrinsics(self):
            return None

        def _pose(self):
            return None

    task, events = cell_with_scale(1000.0)
    cams = [Camera("cam_a"), Camera("cam_b")]
    for cam in cams:
        cam.configure(), cam.activate()
        inject(cam, FaultSpec(cam.name, "capture", "disconnected", at=(1,)))
    assert tick(Capture(cams), task) is Status.FAILURE
    faults = [d for k, d in events if k == "fault"]
    assert [f["device"] for f in faults] == ["cam_a", "cam_b"]  # each once, though the last one fails the step
    assert [d["ok"] for k, d in events if k == "recovery"] == [True, True]
    assert tick(Capture(cams), task) is Status.SUCCESS  # reconnected: the next capture has both views


class _WeighOnce(TaskBehaviour):
    """Weighs the tote once and keeps what `weigh` gave."""

    def step(self):
        self.grams = yield from self.weigh(self.task.cell.scale_of("tote"))
        return Status.SUCCESS


def _failing_scale(task, failures: int):
    scale = task.cell.scale_of("tote")
    real, left = scale._reading, [failures]

    def reading():
        if left[0] > 0:
            left[0] -= 1
            raise DeviceTimeout("tote_scale", "reading", "no answer in 0.5 s")
        return real()
    scale._reading = reading
    return scale


def test_a_scale_that_times_out_once_is_reconnected_and_read_again(cell_with_scale):
    task, events = cell_with_scale(640.0)
    _failing_scale(task, failures=1)
    weigh = _WeighOnce()
    assert tick(weigh, task) is Status.SUCCESS
    assert weigh.grams == 640.0  # the weight is not lost to one timeout
    assert [e for e, _ in events] == ["fault", "recovery"] and events[0][1]["degraded"] is True


def test_a_scale_that_fails_twice_leaves_the_task_without_its_reading(cell_with_scale):
    task, events = cell_with_scale(640.0)
    _failing_scale(task, failures=2)
    weigh = _WeighOnce()
    assert tick(weigh, task) is Status.SUCCESS
    assert weigh.grams is None
    assert [e for e, _ in events] == ["fault", "recovery", "fault", "recovery"]


class WeighAndReconcile(TaskBehaviour):
    """What CaptureSource does with the source scale: read it, then reconcile the tracker."""

    def step(self):
        grams = yield from self.weigh(self.task.cell.scale_of("tote"))
        yield from reconcile_source(self, grams)
        return Status.SUCCESS


@pytest.fixture
def stow_tote(scripted):
    def make(grams_now, last_g=1000.0):
        """A stow's tote listing three unidentified objects, last weighed at `last_g`."""
        task, events = scripted(tote_grams=grams_now)
        task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown"] * 3})
        if last_g is not None:
            task.state.note_reading("tote", last_g / 1000.0)
        py_trees.blackboard.Blackboard.clear()
        return task, events
    return make


def test_an_object_that_left_the_tote_unseen_leaves_the_tracker_too(stow_tote):
    task, events = stow_tote(880.0)  # 120 g gone since the tree last accounted for the tote
    assert tick(WeighAndReconcile(), task) is Status.SUCCESS
    assert task.state.snapshot()["tote"] == ["unknown", "unknown"]
    assert events == [("unseen_change", {"location": "tote", "change_g": -120.0, "item": "unknown"})]
    assert task.state.weighed["tote"] == pytest.approx(0.88)  # the next capture compares with this


def test_an_object_knocked_into_a_bin_unseen_is_tracked_in_the_bin_whose_scale_gained_it(stow_tote):
    task, events = stow_tote(880.0)
    scale_under_bin_a(task, 620.0)
    task.state.note_reading("bin-a", 0.5)  # bin-a holds an unidentified object, weighed at 500 g
    task.state.add("bin-a", "unknown")
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot()["tote"] == ["unknown", "unknown"]
    assert task.state.snapshot()["bin-a"] == ["unknown", "unknown"]
    assert events == [("unseen_change", {"location": "tote", "change_g": -120.0, "item": "unknown",
                                         "other": "bin-a"})]


def test_an_object_that_came_into_the_tote_unseen_is_listed_there(stow_tote):
    task, events = stow_tote(1150.0)
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot()["tote"] == ["unknown"] * 4
    assert [k for k, _ in events] == ["unseen_change"]


@pytest.mark.parametrize("grams_now, last_g", [(985.0, 1000.0), (700.0, None)])
def test_scale_noise_or_a_first_reading_changes_nothing(stow_tote, grams_now, last_g):
    task, events = stow_tote(grams_now, last_g)
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot()["tote"] == ["unknown"] * 3 and events == []
    assert task.state.weighed["tote"] == pytest.approx(grams_now / 1000.0)


@pytest.mark.parametrize("grams_now, listed, says", [
    (168.0, 2, "source is empty to the cameras, but its scale reads 168 g and the tracker lists 2 there"),
    (3.0, 0, "source is empty"),
    (25.0, 1, "source is empty to the cameras, but its scale reads 25 g and the tracker lists 1 there"),
])
def test_a_source_the_cameras_call_empty_says_what_its_scale_and_the_tracker_still_hold(scripted, grams_now,
                                                                                       listed, says):
    task, _ = scripted(tote_grams=grams_now)
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown"] * listed})
    py_trees.blackboard.Blackboard.clear()
    write(source_empty=True, source_grams_before=grams_now)
    check = SourceEmpty("source empty?")
    assert tick(check, task) is Status.SUCCESS and check.feedback_message == says


def test_a_put_back_the_scale_cannot_confirm_is_checked_at_the_next_capture(cell_with_scale):
    """A double pick put back while the tote scale times out twice: the tracker keeps the
    cup in the tote, as if all were back. It was not (it fell outside on the way up): the
    next capture's reading, 200 g short of the one before the pick, takes it out."""
    task, events = cell_with_scale(800.0)
    task.masses = {"cup": 0.2, "mug": 0.35}
    task.cell.suction.on()
    write(recognition=RecognitionResult("mug", 0.9, [("mug", 0.9)], measured_mass=0.55, double_pick=True),
          source_grams_before=1000.0)
    _failing_scale(task, failures=2)
    assert tick(SinglePick(), task) is Status.FAILURE
    assert [k for k, _ in events] == ["put_back", "fault", "recovery", "fault", "recovery"]
    assert task.state.snapshot()["tote"] == ["cup"]  # unweighed: assumed back
    del events[:]
    assert tick(WeighAndReconcile(), task) is Status.SUCCESS
    assert events == [("unseen_change", {"location": "tote", "change_g": -200.0, "item": "cup"})]
    assert task.state.snapshot()["tote"] == []


def test_two_objects_that_left_the_tote_unseen_take_two_entries_with_them(stow_tote):
    """A lifted object carried two riders over the wall: the tote is 746 g short, which no
    one item weighs but the socks and the foil together do; the tracker lists two fewer."""
    task, events = stow_tote(254.0)
    task.masses = {"socks": 0.356, "foil": 0.39, "cup": 0.2, "brick": 0.9}
    assert tick(WeighAndReconcile(), task) is Status.SUCCESS
    assert task.state.snapshot()["tote"] == ["unknown"]
    assert events == [("unseen_change", {"location": "tote", "change_g": -746.0, "items": ["unknown", "unknown"]})]


def test_what_the_tracker_lists_in_a_source_its_scale_and_cameras_call_empty_is_not_there(scripted):
    """The cameras see nothing and the tote's scale reads 3 g, yet the tracker lists an
    unidentified object and the cup there (one went out unweighed with another): neither
    is there. bin-a's scale reads the cup's 200 g more than the tracker expects there, so
    the cup is in bin-a; the other left the cell."""
    task, events = scripted(tote_grams=3.0)
    task.masses = {"cup": 0.2}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["unknown", "cup"]}, task.masses)
    scale_under_bin_a(task, 200.0)
    py_trees.blackboard.Blackboard.clear()
    write(source_empty=True, source_grams_before=3.0)
    check = SourceEmpty("source empty?")
    assert tick(check, task) is Status.SUCCESS and check.feedback_message == "source is empty"
    assert task.state.snapshot() == {"tote": [], "bin-a": ["cup"]}
    assert events == [("not_there", {"location": "tote", "items": ["unknown", "cup"], "found_in": [None, "bin-a"]})]


def test_an_entry_light_enough_to_hide_under_the_scales_reading_stays_listed(scripted):
    """The tote's scale reads 18 g: a 24 g tape may still lie there unseen (its weight is
    within `policy.by_weight_kg` of the reading), the 200 g cup may not."""
    task, events = scripted(tote_grams=18.0)
    task.masses = {"cup": 0.2, "tape": 0.024}
    task.state = StateTracker.for_locations(task.cell.locations, {"tote": ["tape", "cup"]}, task.masses)
    py_trees.blackboard.Blackboard.clear()
    write(source_empty=True, source_grams_before=18.0)
    check = SourceEmpty("source empty?")
    assert tick(check, task) is Status.SUCCESS
    assert task.state.snapshot()["tote"] == ["tape"]
    assert [e for e, _ in events] == ["not_there"] and events[0][1]["items"] == ["cup"]
    assert check.feedback_message == "source is empty to the cameras, but the tracker lists 1 there"


def test_a_loss_shared_between_a_bin_and_no_bin_takes_an_entry_to_each(stow_tote):
    """The tote is 622 g short; no scale gained all of it, bin-a's gained 100 g: a double
    pick let go over the wall between them dropped the index cards into bin-a and the
    spray bottle to the floor. One entry goes to bin-a, one leaves for no location and is
    kept as unplaced, with its weight, for a later gain to find."""
    task, events = stow_tote(378.0)
    task.masses = {"cards": 0.102, "spray": 0.52, "cup": 0.2}
    scale_under_bin_a(task, 600.0)
    task.state.note_reading("bin-a", 0.5)
    task.state.add("bin-a", "unknown")
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot() == {"tote": ["unknown"], "bin-a": ["unknown", "unknown"]}
    assert events == [("unseen_change", {"location": "tote", "change_g": -622.0, "items": ["unknown", "unknown"],
                                         "found_in": ["bin-a", None]})]
    assert [(u.entries, round(u.kg, 3)) for u in task.state.unplaced] == [(("unknown",), 0.522)]
    assert task.state.weighed["bin-a"] == pytest.approx(0.6)  # bin-a's gain is explained now


def test_a_gain_that_a_bin_lost_brings_every_entry_that_weighs_it(stow_tote):
    """A grasp near the wall pulled two objects off bin-a's pile into the tote: the tote
    gained 210 g and bin-a lost as much, the mouse traps (94 g) and an unidentified one
    (the 116 g robots book is the only untracked item that fits). Both entries move."""
    task, events = stow_tote(1210.0)
    task.masses = {"mouse_traps": 0.094, "robots": 0.116, "brick": 0.9}
    scale_under_bin_a(task, 290.0)
    for entry in ("mouse_traps", "unknown"):
        task.state.add("bin-a", entry)
    task.state.note_reading("bin-a", 0.5)
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot() == {"tote": ["mouse_traps"] + ["unknown"] * 4, "bin-a": []}
    assert events == [("unseen_change", {"location": "tote", "change_g": 210.0, "items": ["mouse_traps", "unknown"],
                                         "other": "bin-a"})]


def test_a_gain_nothing_lost_is_what_left_for_no_location_and_weighs_as_much(stow_tote):
    """The pie plates (104 g) left the tote for no bin the scales could name (they lay across
    the wall); now the tote is 104 g heavier and no scale lighter: they are back."""
    task, events = stow_tote(1104.0)
    task.masses = {"pie_plates": 0.104, "cup": 0.2}
    task.state.note_unplaced(["pie_plates"], 0.104, "tote")
    tick(WeighAndReconcile(), task)
    assert sorted(task.state.snapshot()["tote"]) == ["pie_plates", "unknown", "unknown", "unknown"]
    assert events == [("unseen_change", {"location": "tote", "change_g": 104.0, "item": "pie_plates"})]
    assert task.state.unplaced == []


def test_a_loss_as_heavy_as_a_bins_unexplained_arrival_went_there(stow_tote):
    """bin-a gained 104 g at its last placement that nothing explained (knocked in during
    the transfer; that reading is noted); the tote, weighed after, is 104 g short: the
    object is in bin-a."""
    task, events = stow_tote(896.0)
    task.masses = {"pie_plates": 0.104, "cup": 0.2}
    scale_under_bin_a(task, 604.0)
    task.state.note_reading("bin-a", 0.604)
    task.state.note_arrival("bin-a", 0.104)
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot() == {"tote": ["unknown", "unknown"], "bin-a": ["unknown"]}
    assert events == [("unseen_change", {"location": "tote", "change_g": -104.0, "item": "unknown",
                                         "other": "bin-a"})]
    assert task.state.arrivals == []


def test_an_object_the_source_no_longer_listed_is_still_listed_where_its_scale_says_it_went(stow_tote):
    """The tote's list is already empty (an object picked from beside it took one of its
    entries), yet its scale lost 72 g and bin-a's gained 72 g: bin-a lists an unidentified
    object more, as its scale says, rather than nothing moving."""
    task, events = stow_tote(928.0)
    task.masses = {"spoons": 0.072, "cup": 0.2}
    task.state.contents["tote"] = []
    scale_under_bin_a(task, 572.0)
    task.state.note_reading("bin-a", 0.5)
    tick(WeighAndReconcile(), task)
    assert task.state.snapshot() == {"tote": [], "bin-a": ["unknown"]}
    assert events == [("unseen_change", {"location": "tote", "change_g": -72.0, "item": "unknown", "other": "bin-a"})]
