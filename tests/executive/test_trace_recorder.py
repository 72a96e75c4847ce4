"""The recorder's sources beyond the tree: HAL calls through device proxies, and the
pictures drawn from blackboard values."""
import cv2
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from executive.trace import TraceRecorder
from executive.trace.artifacts import ArtifactRenderer
from executive.trace.model import load_trace, read_trace
from executive.trace.schema import validate_trace
from hal.cell import Cell, RecognitionStationInfo
from hal.errors import DeviceFault, LifecycleError
from hal.interfaces import GroundTruth, LifecycleState, Scale
from hal.types import ScaleReading
from perception.types import Bounds, Heightmap, SuctionProposal


class FakeScale(Scale):
    def __init__(self, name="scale"):
        super().__init__(name)
        self.grams = 120.0
        self.fail = False

    def _reading(self):
        if self.fail:
            raise DeviceFault(self.name, "reading", "cable unplugged")
        return ScaleReading(self.grams, True, 1.5)

    def _tare(self):
        self.grams = 0.0

    def _zero(self):
        pass


class FakeTruth(GroundTruth):
    def _held_object(self):
        return None

    def _last_picked(self):
        return None

    def _contents(self, location):
        return []

    def _sim_time(self):
        return 0.0


class Weigh(py_trees.behaviour.Behaviour):
    def __init__(self, cell):
        super().__init__("weigh")
        self.cell = cell

    def update(self):
        scale = self.cell.devices["scale"]
        try:
            self.feedback_message = f"{scale.reading().grams:.0f} g"
        except DeviceFault as exc:
            self.feedback_message = str(exc)
            return Status.FAILURE
        return Status.SUCCESS


def test_hal_calls_are_recorded_with_duration_and_result_or_error(tmp_path):
    scale, truth = FakeScale(), FakeTruth("truth")
    for dev in (scale, truth):
        dev.configure()
        dev.activate()
    cell = Cell(devices={"scale": scale, "truth": truth}, locations={},
                recognition=RecognitionStationInfo((0.0, 0.0, 0.0), ()))
    weigh = Weigh(None)
    tree = py_trees.trees.BehaviourTree(py_trees.composites.Sequence("root", memory=False, children=[weigh]))
    recorder = TraceRecorder(tmp_path / "trace.jsonl", tree, {}, artifacts=None)
    traced = weigh.cell = recorder.trace_devices(cell)  # as the runner hands the task its cell
    proxy = traced.devices["scale"]
    assert isinstance(proxy, Scale) and traced.devices["truth"] is truth  # ground truth is not recorded
    assert proxy.name == "scale" and proxy.state is LifecycleState.ACTIVE and cell.devices["scale"] is scale

    tree.tick()
    scale.fail = True
    tree.tick()
    with pytest.raises(LifecycleError):  # between ticks (belongs to the next one); the device is in FAULT now
        proxy.tare()
    recorder.close()

    records = read_trace(tmp_path / "trace.jsonl")
    assert validate_trace(records) == []
    hal = [r for r in records if r.get("type") == "hal"]
    assert [(e["tick"], e["operation"]) for e in hal] == [(1, "reading"), (2, "reading"), (3, "tare")]
    ok, bad = hal[0], hal[1]
    assert ok["device"] == "scale" and ok["role"] == "scale" and ok["duration_s"] >= 0
    assert ok["result"] == {"_class": "ScaleReading", "grams": 120.0, "stable": True, "timestamp": 1.5}
    assert bad["error"] == "DeviceFault" and "cable unplugged" in bad["detail"] and "result" not in bad
    assert hal[2]["error"] == "LifecycleError"
    assert scale.state is LifecycleState.FAULT  # the proxy changed nothing about the device's behaviour
    trace = load_trace(tmp_path / "trace.jsonl")
    assert trace.ticks[1].failed() and not trace.ticks[0].failed()
    assert trace.ticks[1].visits[1].feedback.endswith("cable unplugged")


def _heightmap():
    rows, cols, res = 100, 150, 0.004
    color = np.full((rows, cols, 3), 90, np.uint8)
    height = np.zeros((rows, cols), np.float32)
    height[40:60, 60:90] = 0.05
    mask = height > 0
    return Heightmap(color, height, mask, np.ones_like(mask), np.zeros_like(mask),
                     Bounds((-0.3, 0.3), (-0.2, 0.2), (0.0, 0.3)), res)


def _proposal(x, y, score, primitive="suction-down"):
    return SuctionProposal(np.array([x, y, 0.05]), np.array([0.0, 0.0, 1.0]), primitive, score, (0, 0))


class _Decision:
    def __init__(self, alternatives):
        self.alternatives = alternatives


def test_the_affordance_picture_marks_the_chosen_proposal(tmp_path):
    chosen = _proposal(0.0, 0.0, 0.9)
    storage = {"/task/heightmap": _heightmap(),
               "/task/proposals": [chosen, _proposal(0.05, 0.02, 0.5), _proposal(-0.1, 0.1, 0.2, "suction-side")],
               "/task/decision": _Decision([chosen, _proposal(0.05, 0.02, 0.5)])}
    renderer = ArtifactRenderer(tmp_path / "artifacts", tmp_path)
    made = renderer.render(7, {"/task/heightmap", "/task/proposals", "/task/decision"}, storage,
                           [("attempt", {"position": [0.0, 0.0, 0.05], "success": True})])
    assert made == [{"kind": "affordance", "path": "artifacts/tick-0007-affordance.png",
                     "caption": "3 proposals; chosen suction-down 0.90 at (0.000, 0.000, 0.050)"}]
    img = cv2.imread(str(tmp_path / made[0]["path"]))
    assert img.shape == (200, 300, 3)  # the heightmap at 2 pixels a cell
    # (0, 0) is the middle of the bin: a white ring of radius 10 around it, a green dot in it
    u, v = 150, 100
    ring = img[v - 11:v + 12, u - 11:u + 12].reshape(-1, 3)
    assert (ring.min(axis=1) > 240).sum() > 20
    b, g, r = img[v, u]
    assert g > 180 and r < 80 and b < 80
    # heat where the proposals are (the second one, at (0.05, 0.02)), none far from them
    assert img[5, 5].tolist() == [90, 90, 90] and img[90, 175].tolist() != [90, 90, 90]


def test_pictures_use_only_values_written_in_the_tick(tmp_path):
    storage = {"/task/heightmap": _heightmap(), "/task/proposals": [_proposal(0.0, 0.0, 0.9)],
               "/task/decision": _Decision([_proposal(0.0, 0.0, 0.9)])}
    renderer = ArtifactRenderer(tmp_path / "a", tmp_path)
    assert renderer.render(1, {"/task/frames"}, storage, []) == []  # nothing drawn in ticks without those keys
    made = renderer.render(2, {"/task/heightmap"}, storage, [])  # proposals and decision are from an earlier tick
    assert made[0]["caption"] == "no proposals"


def test_a_picture_that_cannot_be_drawn_is_an_error_entry_not_a_failed_run(tmp_path):
    renderer = ArtifactRenderer(tmp_path / "a", tmp_path)
    made = renderer.render(3, {"/task/heightmap"}, {"/task/heightmap": "not a heightmap"}, [])
    assert made[0]["kind"] == "affordance" and "error" in made[0] and "path" not in made[0]


def test_the_recorder_restores_the_blackboard_activity_stream(tmp_path):
    stream = py_trees.blackboard.Blackboard.activity_stream
    py_trees.blackboard.Blackboard.activity_stream = None
    try:
        tree = py_trees.trees.BehaviourTree(py_trees.behaviours.Success("s"))
        recorder = TraceRecorder(tmp_path / "t.jsonl", tree, {}, artifacts=None)
        assert py_trees.blackboard.Blackboard.activity_stream is not None
        tree.tick()
        recorder.close()
        recorder.close()  # idempotent
        assert py_trees.blackboard.Blackboard.activity_stream is None
        assert [r["kind"] for r in read_trace(tmp_path / "t.jsonl")] == ["header", "tick", "end"]
    finally:
        py_trees.blackboard.Blackboard.activity_stream = stream


@pytest.mark.parametrize("nodes", [1, 7])
def test_node_ids_are_stable_for_a_tree_shape(tmp_path, nodes):
    def build():
        return py_trees.composites.Sequence("r", memory=False, children=[
            py_trees.behaviours.Success(f"c{k}") for k in range(nodes)])

    a = TraceRecorder(tmp_path / "a.jsonl", py_trees.trees.BehaviourTree(build()), {}, artifacts=None)
    b = TraceRecorder(tmp_path / "b.jsonl", py_trees.trees.BehaviourTree(build()), {}, artifacts=None)
    a.close()
    b.close()
    assert read_trace(tmp_path / "a.jsonl")[0]["tree"] == read_trace(tmp_path / "b.jsonl")[0]["tree"]
