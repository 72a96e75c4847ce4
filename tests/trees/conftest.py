"""A scripted cell: HAL devices that do what the test says, and record what they were told."""
from __future__ import annotations

import pytest
from scripted_devices import FixedScale, ScriptedArm, ScriptedSuction

from executive.clock import ManualClock
from executive.config import PlannerConfig
from executive.planner import Planner
from hal.cell import Cell, RecognitionStationInfo
from hal.registry import LocationInfo
from trees.context import TaskContext


@pytest.fixture
def scripted():
    def make(good_spots=(), surface_z=lambda x, y: 0.03, tote_grams=None):
        """A cell of a scripted arm and suction cup; `tote_grams` puts a FixedScale under the tote."""
        arm = ScriptedArm(surface_z)
        suction = ScriptedSuction(arm, good_spots)
        devices = {"arm": arm, "suction": suction}
        tote = LocationInfo("tote", "source", (0.0, 0.0, 0.0), (0.6, 0.4), 0.12)
        if tote_grams is not None:
            devices["tote_scale"] = FixedScale(tote_grams)
            tote.scale = "tote_scale"
        bin_a = LocationInfo("bin-a", "storage", (0.0, 0.5, 0.0), (0.6, 0.4), 0.12)
        cell = Cell(devices, {"tote": tote, "bin-a": bin_a}, RecognitionStationInfo((0.6, 0.0, 0.5), ()))
        cell.start()
        clock = ManualClock()
        planner = Planner(PlannerConfig(), clock)
        events = []
        task = TaskContext(cell=cell, planner=planner, clock=clock, budget_s=100.0,
                           emit=lambda kind, **data: events.append((kind, data)))
        return task, events

    return make

