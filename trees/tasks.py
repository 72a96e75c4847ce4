"""The task trees: until the task is done or time is up, pick, recognize, place.

    stow (selector)                          pick (selector)
    ├── source empty?                        ├── order fulfilled?    (the goal: every ordered
    ├── wind down                            │                        item in its box)
    │   ├── time to stop?                    ├── wind down
    │   └── put down what is held            └── work
    └── work (selector, memory)                  ├── keep going ── attempt
        ├── keep going (SuccessIsRunning)        └── recovered ── recover
        │   └── attempt
        └── recovered (SuccessIsRunning)
            └── recover

    attempt (sequence, memory)
    ├── choose source      (stow: the tote; pick: the bin with the most wanted items)
    ├── capture source
    ├── propose suction    (sets source_empty when nothing is left, to the cameras or to the
    │                       source scale and the tracker)
    ├── propose grasps     (grasp down and flush grasps, when the cell has jaws)
    ├── prefer targets     (pick: proposals on what looks like a wanted item score higher)
    ├── select proposal    (planner: scores, gammas, suppression, alternatives)
    ├── pick with primitive (each alternative with its primitive, then lift: trees/primitives.py)
    ├── present to cameras
    ├── still holding?     (dropped in transfer: perceive again)
    ├── recognize          (product images + weight delta, among what the source holds)
    ├── single pick?       (a double pick goes back into the source)
    └── place              (the goal's destination: a storage bin, the order's box, or
                            back into another bin for a non-target)
    recover: trees/recovery.py (device faults); wind down: trees/wind_down.py (budget
    spent, attempts used, operator stop: put down what is held, then end)

An attempt runs over many ticks: its behaviours return RUNNING while their actions run
(trees/base.py). The root is a selector without memory, so every tick looks at the
finishing conditions first and the wind-down branch preempts a running attempt (halting
it) as soon as the budget is spent or a stop is asked for. `work` has memory: a running
recovery goes on until it is done, rather than the attempt starting over above it, and
after a failed attempt the recovery runs. The root returns SUCCESS when
the task is finished or wound down, RUNNING while an attempt or a recovery runs, after a
successful attempt or a recovered fault (the task goes on), and FAILURE after a failed
attempt (the runner ticks again; the planner remembers the failure).
"""
from __future__ import annotations

import py_trees

from trees.checks import SinglePick, StillHolding
from trees.conditions import GoalReached, SourceEmpty
from trees.perceive import CaptureSource, ChooseSource, PreferTargets, ProposeGrasps, ProposeSuction
from trees.pick import PickWithPrimitives, SelectProposal
from trees.place import PlaceInStorage
from trees.recognize import PresentToCameras, Recognize
from trees.recovery import create_recovery_tree
from trees.wind_down import create_wind_down


def create_attempt() -> py_trees.behaviour.Behaviour:
    """One grasp-first-then-recognize cycle, the same for both tasks (the goal differs)."""
    return py_trees.composites.Sequence("attempt", memory=True, children=[
        ChooseSource("choose source"),
        CaptureSource("capture source"),
        ProposeSuction("propose suction"),
        ProposeGrasps("propose grasps"),
        PreferTargets("prefer targets"),
        SelectProposal("select proposal"),
        PickWithPrimitives("pick with primitive"),
        PresentToCameras("present to cameras"),
        StillHolding("still holding?"),
        Recognize("recognize"),
        SinglePick("single pick?"),
        PlaceInStorage("place"),
    ])


def _task_tree(name: str, done: py_trees.behaviour.Behaviour) -> py_trees.behaviour.Behaviour:
    return py_trees.composites.Selector(name, memory=False, children=[
        done,
        create_wind_down(),
        py_trees.composites.Selector("work", memory=True, children=[
            py_trees.decorators.SuccessIsRunning("keep going", create_attempt()),
            py_trees.decorators.SuccessIsRunning("recovered", create_recovery_tree()),
        ]),
    ])


def create_stow_tree() -> py_trees.behaviour.Behaviour:
    return _task_tree("stow", SourceEmpty("source empty?"))


def create_pick_tree() -> py_trees.behaviour.Behaviour:
    return _task_tree("pick", GoalReached("order fulfilled?"))


TREES = {"stow": create_stow_tree, "pick": create_pick_tree}
