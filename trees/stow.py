"""The stow tree: until the source is empty or time is up, pick, recognize, place.

    stow (selector)
    ├── source empty?          done: SUCCESS ends the task
    ├── budget spent?          done: SUCCESS ends the task
    ├── attempt succeeded? keep going (SuccessIsRunning)
        └── attempt (sequence, memory)
            ├── capture source
            ├── propose suction    (sets source_empty when nothing is left)
            ├── select proposal    (planner: scores, suppression, alternatives)
            ├── suction pick       (guarded approach, vacuum, try alternatives)
            ├── lift
            ├── present to cameras
            ├── still holding?     (dropped in transfer: perceive again)
            ├── recognize          (product images + weight delta)
            ├── single pick?       (a double pick goes back into the source)
            └── place in storage
    └── recovered? keep going (SuccessIsRunning)
        └── recover            (trees/recovery.py: device faults)

One tick is one attempt. The root returns SUCCESS when the task is finished, RUNNING
after a successful attempt or a recovered fault (the task goes on) and FAILURE after a
failed attempt (the runner ticks again; the planner remembers the failure).
"""
from __future__ import annotations

import py_trees

from trees.checks import SinglePick, StillHolding
from trees.conditions import BudgetSpent, SourceEmpty
from trees.perceive import CaptureSource, ProposeSuction
from trees.pick import Lift, SelectProposal, SuctionPick
from trees.place import PlaceInStorage
from trees.recognize import PresentToCameras, Recognize
from trees.recovery import create_recovery_tree


def create_stow_tree() -> py_trees.behaviour.Behaviour:
    attempt = py_trees.composites.Sequence("attempt", memory=True, children=[
        CaptureSource("capture source"),
        ProposeSuction("propose suction"),
        SelectProposal("select proposal"),
        SuctionPick("suction pick"),
        Lift("lift"),
        PresentToCameras("present to cameras"),
        StillHolding("still holding?"),
        Recognize("recognize"),
        SinglePick("single pick?"),
        PlaceInStorage("place in storage"),
    ])
    return py_trees.composites.Selector("stow", memory=False, children=[
        SourceEmpty("source empty?"),
        BudgetSpent("budget spent?"),
        py_trees.decorators.SuccessIsRunning("keep going", attempt),
        py_trees.decorators.SuccessIsRunning("recovered", create_recovery_tree()),
    ])
