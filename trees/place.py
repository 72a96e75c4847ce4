"""Place the held object where the task wants it: over a spot, lower until contact, release."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.checks import report_drop
from trees.tools import carry_over, holding, lower_and_release

CONFIRM_FRACTION = 0.5  # the bin's scale must gain at least this share of the object's mass


class PlaceInStorage(TaskBehaviour):
    """The goal says where the recognized object goes (a storage bin in a stow, the order's
    box or back into another bin in a pick), the planner picks the spot; the destination's
    scale confirms the placement."""

    READS = ("recognition", "source_grams_before")
    WRITES = ("placed",)

    def step(self) -> Status:
        cell, motion, planner = self.task.cell, self.task.motion, self.task.planner
        arm = cell.arm
        recognition = self.read("recognition")
        name = recognition.name if recognition is not None else None
        goal = self.task.goal
        bin_name = goal.destination(name, self.source()) if goal is not None else planner.choose_bin(cell.storage())
        loc = cell.locations[bin_name]
        scale = cell.scale_of(bin_name)
        before = self.weigh(scale) if scale is not None else None
        spot = planner.place_spot(loc.center, loc.size, planner.placed(bin_name))
        carry_over(cell, spot, motion)
        if not holding(cell):  # lost on the way here: nothing to place, and the tracker must know
            self.feedback_message = report_drop(self, name, where="on the way to the destination",
                                                name_by_weight=False)
            return Status.FAILURE
        down = lower_and_release(cell, spot, motion)
        gained = None if before is None else (self.weigh(scale) - before) / 1000.0
        expected = self.task.masses.get(name) if name else None
        confirmed = gained is None or expected is None or gained >= CONFIRM_FRACTION * expected
        self.bb.placed = {"bin": bin_name, "name": name, "gained_kg": gained, "confirmed": confirmed}
        self.task.emit("place", bin=bin_name, name=name, gained_kg=None if gained is None else round(gained, 4),
                       confirmed=confirmed, contact=down.hit)
        self._track(name, bin_name, recognition, gained)
        self.feedback_message = f"{name or 'unknown'} in {bin_name}" + ("" if confirmed else " (scale disagrees)")
        return Status.SUCCESS

    def _track(self, name: str | None, bin_name: str, recognition, gained: float | None) -> None:
        """Tell the state tracker, and check the move against both scales."""
        state = self.task.state
        if state is None:
            return
        source = self.source()
        change = state.move(name or "unknown", source, bin_name, self.task.clock.now())
        measured = {}
        if recognition is not None and recognition.measured_mass is not None:
            measured[source] = -recognition.measured_mass
        if gained is not None:
            measured[bin_name] = gained
        for d in state.check(change, measured):
            self.task.emit("discrepancy", location=d.location, item=change.item,
                           expected_kg=round(d.expected_kg, 4), measured_kg=round(d.measured_kg, 4))
