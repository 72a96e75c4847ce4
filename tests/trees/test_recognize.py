"""Recognition against a scripted cell: ambiguity leads to another look, then to weight."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from hal.cell import RecognitionStationInfo
from hal.interfaces import RGBDCamera
from hal.types import Intrinsics, RGBDFrame, ToolSpec
from perception.recognition import VISUAL_TEMPERATURE, held_view_distances
from trees.context import MotionSettings, PolicySettings
from trees.recognize import Recognize
from trees.tools import gripping, use_tool
from scripted_devices import Jaws, ToolArm
from ticking import run_routine, run_to_end

UP = np.array([[1.0, 0, 0, 0.6], [0, 1.0, 0, 0.0], [0, 0, 1.0, 0.08], [0, 0, 0, 1]])  # at z 0.08, looking up


class UpCamera(RGBDCamera):
    """An upward camera that always sees an object hanging 12 cm below the tool."""

    serial = "up-0"

    def __init__(self):
        super().__init__("rec_cam")
        self.captures = 0

    def _capture(self):
        self.captures += 1
        depth = np.zeros((60, 80), np.float32)
        depth[20:40, 30:50] = 0.30  # the tool centre point is 0.42 m away
        color = np.zeros((60, 80, 3), np.uint8)
        return RGBDFrame(color, depth, self._intrinsics(), UP, 0.0, self.serial)

    def _intrinsics(self):
        return Intrinsics(80, 60, 60.0, 60.0, 39.5, 29.5)

    def _pose(self):
        return UP


class ScriptedRecognizer:
    """Visual distances per look, in order; the last one repeats (the recognizer interface
    of perception.recognition.ProductIndex: view_distances and temperature)."""

    temperature = VISUAL_TEMPERATURE

    def __init__(self, looks):
        self.looks, self.calls = looks, 0

    def view_distances(self, views, tcp_world, distances):
        return held_view_distances(self, views, tcp_world, distances)

    def distances(self, image, mask):
        look = self.looks[min(self.calls, len(self.looks) - 1)]
        self.calls += 1
        return dict(look)


@pytest.fixture
def station(scripted):
    def make(looks, masses, grams_after):
        task, events = scripted(tote_grams=grams_after)
        cam = UpCamera()
        cam.configure()
        cam.activate()
        task.cell.devices["rec_cam"] = cam
        task.cell.recognition = RecognitionStationInfo((0.6, 0.0, 0.5), ("rec_cam",))
        task.recognizer = ScriptedRecognizer(looks)
        task.masses = masses
        py_trees.blackboard.Blackboard.clear()
        writer = py_trees.blackboard.Client(name="test")
        for key, value in {"recognition_frames": [cam.capture()], "tcp_at_capture": np.array([0.6, 0.0, 0.5]),
                           "source_grams_before": 1000.0}.items():
            writer.register_key(key=f"/task/{key}", access=py_trees.common.Access.WRITE)
            writer.set(f"/task/{key}", value)
        behaviour = Recognize()
        behaviour.setup(task=task)
        return behaviour, task, events, cam
    return make


def result_of(behaviour):
    assert run_to_end(behaviour, behaviour.task)[0] is Status.SUCCESS
    return py_trees.blackboard.Blackboard.get("/task/recognition")


def test_a_clear_first_look_is_enough(station):
    rec, task, events, cam = station([{"cup": 0.05, "box": 0.6}], {"cup": 0.2, "box": 0.21}, 800.0)
    result = result_of(rec)
    assert result.name == "cup" and result.confidence > 0.9
    assert cam.captures == 1 and events[-1][1]["presentations"] == 1


def test_an_ambiguous_look_turns_the_object_and_looks_again(station):
    looks = [{"cup": 0.3, "box": 0.3}, {"cup": 0.05, "box": 0.6}]  # the second side tells them apart
    rec, task, events, cam = station(looks, {"cup": 0.2, "box": 0.2}, 800.0)  # same weights: no help
    result = result_of(rec)
    assert result.name == "cup"
    assert cam.captures == 2 and events[-1][1]["presentations"] == 2
    turned = task.cell.arm.at.orientation
    assert not np.allclose(turned, (1.0, 0.0, 0.0, 0.0))  # the tool was turned about its axis


def test_an_object_in_the_jaws_is_not_turned_for_another_look(station):
    """The jaws hold by friction, often off the centre of mass: a turn swings the object
    out of them (stow seed 505: the toilet brush fell out of the cell). An ambiguous look
    goes on to the weight, and else to unknown, without turning."""
    looks = [{"cup": 0.3, "box": 0.3}, {"cup": 0.05, "box": 0.6}]
    rec, task, events, cam = station(looks, {"cup": 0.2, "box": 0.2}, 800.0)
    arm = ToolArm()
    arm.declare_tools([ToolSpec("cup", "suction"), ToolSpec("fingers", "jaws")])
    jaws = Jaws()
    for device in (arm, jaws):
        device.configure()
        device.activate()
    task.cell.devices.update(arm=arm, jaws=jaws)
    run_routine(use_tool(task.cell, "gripper", MotionSettings()))
    assert gripping(task.cell)
    arm.log.clear()
    result = result_of(rec)
    assert cam.captures == 1 and events[-1][1]["presentations"] == 1
    assert events[-1][1]["method"] == "unknown" and result.confidence < PolicySettings().ambiguous_confidence
    assert arm.log == []  # not moved, not turned


def test_weight_decides_when_the_images_pull_the_other_way(station):
    # the images favour the cup as much as the weight favours the box: 50/50 on both looks;
    # by weight alone among the candidates, the box (350 g measured) wins
    looks = [{"cup": 0.0, "box": 0.1}]
    masses = {"cup": 0.33, "box": 0.35}
    rec, task, events, cam = station(looks, masses, 1000.0 - 350.0)
    result = result_of(rec)
    assert result.name == "box" and result.confidence > PolicySettings().ambiguous_confidence
    assert events[-1][1]["method"] == "weight among candidates" and cam.captures == 2


def test_still_ambiguous_is_unknown(station):
    looks = [{"cup": 0.3, "box": 0.3}]
    rec, task, events, cam = station(looks, {"cup": 0.2, "box": 0.2}, 800.0)
    result = result_of(rec)
    assert events[-1][1]["method"] == "unknown" and result.confidence < PolicySettings().ambiguous_confidence
    assert cam.captures == 2


def test_a_weight_under_half_the_lightest_item_is_no_weight(station):
    """The tote lost 2 g while the tool holds something (it still leans on the pile): that
    weight would name the lightest item; recognition goes on by sight alone."""
    looks = [{"cup": 0.3, "box": 0.3}]
    rec, task, events, cam = station(looks, {"cup": 0.024, "box": 0.128}, 998.0)
    result = result_of(rec)
    event = events[-1][1]
    assert result.measured_mass is None and event["measured_kg"] is None
    assert event["unusable_weight_kg"] == pytest.approx(0.002)
    assert event["method"] == "unknown"  # not "weight among candidates" naming the 24 g cup


def test_the_held_object_rises_over_the_source_to_the_station_height_before_it_crosses(station):
    # carried across at travel height, what hangs below the tool swept the pile's top over
    # the tote's wall on the station's side (fault-mix seed 34646: three objects at once)
    from hal.types import Pose
    from trees.recognize import PresentToCameras
    _, task, events, cam = station([{"cup": 0.05}], {"cup": 0.2}, 800.0)
    arm = task.cell.arm
    arm.move_to(Pose((-0.1, 0.05, 0.35), (1.0, 0.0, 0.0, 0.0)))  # lifted out of the tote
    arm.log.clear()
    present = PresentToCameras()
    present.setup(task=task)
    assert run_to_end(present, task)[0] is Status.SUCCESS
    moves = [pos for kind, pos in arm.log if kind == "move_to"]
    assert moves[0] == pytest.approx((-0.1, 0.05, 0.5))  # straight up, over the tote
    assert moves[1] == pytest.approx((0.6, 0.0, 0.5))  # then across, at the station's height
    assert arm.at.position == pytest.approx((0.6, 0.0, 0.5)) and cam.captures >= 1
