"""Ticking a behaviour or a tree to its end in a test, as the runner would."""
from __future__ import annotations

import py_trees

from executive.clock import ManualClock
from trees.context import TaskContext


def run_to_end(behaviour, task: TaskContext, max_ticks: int = 2000):
    """Tick `behaviour` (a behaviour or a BehaviourTree) until it stops RUNNING, moving a
    manual clock on by one tick period per tick as the runner's pacing does; returns
    (status, ticks)."""
    tick = behaviour.tick if hasattr(behaviour, "root") else behaviour.tick_once
    node = behaviour.root if hasattr(behaviour, "root") else behaviour
    for n in range(1, max_ticks + 1):
        tick()
        if node.status is not py_trees.common.Status.RUNNING:
            return node.status, n
        if isinstance(task.clock, ManualClock):
            task.clock.advance(task.tick_s)
    raise AssertionError(f"{node.name} still RUNNING after {max_ticks} ticks")


def run_routine(routine):
    """Drive a routine of actions to its end (the scripted devices finish at once)."""
    reply = None
    while True:
        try:
            action = routine.send(reply)
        except StopIteration as done:
            return done.value
        reply = action.wait()
