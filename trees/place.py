"""Place the held object where the task wants it: over a spot, lower until contact, release."""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.checks import report_drop
from trees.tools import carry_over, holding, lower_and_release



class PlaceInStorage(TaskBehaviour):
    """The goal says where the recognized object goes (a storage bin in a stow, the order's
    box or back into another bin in a pick), the planner picks the spot; the destination's
    scale confirms the placement."""

    READS = ("recognition", "source_grams_before")
    WRITES = ("placed",)

    def step(self):
        cell, motion, planner = self.task.cell, self.task.motion, self.task.planner
        arm = cell.arm
        recognition = self.read("recognition")
        name = recognition.name if recognition is not None else None
        goal = self.task.goal
        bin_name = goal.destination(name, self.source()) if goal is not None else planner.choose_bin(cell.storage())
        loc = cell.locations[bin_name]
        scale = cell.scale_of(bin_name)
        before = (yield from self.weigh(scale)) if scale is not None else None
        spot = planner.place_spot(loc.center, loc.size, planner.placed(bin_name))
        yield from carry_over(cell, spot, motion)
        if not holding(cell):  # lost on the way here: nothing to place, and the tracker must know
            self.feedback_message = yield from report_drop(self, name, where="on the way to the destination",
                                                           name_by_weight=False)
            return Status.FAILURE
        with self.task.critical():  # let go and tracked belong together
            change = []
            down = yield from lower_and_release(cell, spot, motion,
                                                released=lambda: change.append(self._moved(name, bin_name)))
            after = None if before is None else (yield from self.weigh(scale))
            gained = None if after is None else (after - before) / 1000.0
        expected = self.task.masses.get(name) if name else None
        confirmed = gained is None or expected is None or gained >= self.task.policy.place_confirm_fraction * expected
        self.bb.placed = {"bin": bin_name, "name": name, "gained_kg": gained, "confirmed": confirmed}
        self.task.emit("place", bin=bin_name, name=name, gained_kg=None if gained is None else round(gained, 4),
                       confirmed=confirmed, contact=down.hit)
        if change and change[0] is not None:
            self._check(change[0], bin_name, recognition, gained)
        self.feedback_message = f"{name or 'unknown'} in {bin_name}" + ("" if confirmed else " (scale disagrees)")
        return Status.SUCCESS

    def _moved(self, name: str | None, bin_name: str):
        """Tell the state tracker the object is in `bin_name` (the moment it is let go)."""
        state = self.task.state
        if state is None:
            return None
        return state.move(name or "unknown", self.source(), bin_name, self.task.clock.now())

    def _check(self, change, bin_name: str, recognition, gained: float | None) -> None:
        """Check the tracked move against both scales."""
        state = self.task.state
        source = self.source()
        measured = {}
        if recognition is not None and recognition.measured_mass is not None:
            measured[source] = -recognition.measured_mass
        if gained is not None:
            measured[bin_name] = gained
        for d in state.check(change, measured):
            self.task.emit("discrepancy", location=d.location, item=change.item,
                           expected_kg=round(d.expected_kg, 4), measured_kg=round(d.measured_kg, 4))
