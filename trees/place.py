"""Place the held object where the task wants it: over a spot, lower until contact, release."""
from __future__ import annotations

from py_trees.common import Status

from perception.recognition import identify
from trees.base import TaskBehaviour
from trees.checks import (account_arrival, account_unseen_change, landed_in, note_reading, reconcile_location,
                          report_drop, weigh_source_against_before)
from trees.tools import carry_over, holding, lower_and_release


class PlaceInStorage(TaskBehaviour):
    """The goal says where the recognized object goes (a storage bin in a stow, the order's
    box or back into another bin in a pick), the planner picks the spot; the destination's
    scale confirms the placement.

    What the tracker is told is what is known: an object recognized without confidence is
    tracked as unidentified where the source listed it so (a stow's tote), unless the
    destination's weight gain, fused with what the cameras saw, names it (weight is what an
    unsure or unweighed recognition lacked); a name the destination's gain contradicts
    (by more than `policy.recheck_gain_kg`: a bad source weight) is decided again that way. An
    object the destination's scale did not gain at all is not there: the scales say
    whether it fell back into the source or into another bin, or left the cell. The
    destination weighed before the placement is checked against its reading after the
    last one: what it lost since (an object on a tall pile that slid over the wall) leaves
    the tracker (`trees.checks.reconcile_location`).
    """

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
        came_unseen = 0.0  # kg the destination gained since its last placement: what fell in meanwhile
        if scale is not None:  # something that fell out of it since the last placement leaves the tracker
            came_unseen = (yield from reconcile_location(self, bin_name, before, gains=False)) or 0.0
        index = planner.place_index(bin_name)
        spot = planner.place_spot(loc.center, loc.size, index)
        yield from carry_over(cell, spot, motion)
        if not holding(cell):  # lost on the way here: nothing to place, and the tracker must know
            self.feedback_message = yield from report_drop(self, name, where="on the way to the destination",
                                                           name_by_weight=False)
            account_arrival(self, bin_name, came_unseen)
            return Status.FAILURE
        unidentified_source = self._source_lists_unidentified()
        tracked = name if self._sure(recognition) or not unidentified_source else None
        with self.task.critical():  # let go and tracked belong together
            change = []
            down = yield from lower_and_release(cell, spot, motion,
                                                released=lambda: change.append(self._moved(tracked, bin_name)))
            planner.note_pile_top(bin_name, index, float(down.pose.xyz[2]))
            after = None if before is None else (yield from self.weigh(scale))
            gained = None if after is None else (after - before) / 1000.0
            note_reading(self, bin_name, after)  # what the next placement's reading is checked against
        expected = self.task.masses.get(name) if name else None
        confirmed = gained is None or expected is None or gained >= self.task.policy.place_confirm_fraction * expected
        self.bb.placed = {"bin": bin_name, "name": name, "gained_kg": gained, "confirmed": confirmed}
        self.task.emit("place", bin=bin_name, name=name, gained_kg=None if gained is None else round(gained, 4),
                       confirmed=confirmed, contact=down.hit, tracked_as=tracked or "unknown")
        self.feedback_message = f"{name or 'unknown'} in {bin_name}" + ("" if confirmed else " (scale disagrees)")
        if change and change[0] is not None:
            self._check(change[0], bin_name, recognition, gained)
            if gained is not None:
                came_unseen = yield from self._account(change[0].item, bin_name, recognition, gained, expected,
                                                       unidentified_source, came_unseen)
        account_arrival(self, bin_name, came_unseen)
        return Status.SUCCESS

    def _account(self, entry: str, bin_name: str, recognition, gained: float, expected: float | None,
                 unidentified_source: bool, came_unseen: float = 0.0):
        """What the destination's gain says of the object tracked as `entry` (`expected`: the
        catalog mass of the name it was recognized as; `came_unseen`: what the destination
        gained between its last placement and this one's first reading). Returns what of
        `came_unseen` this pick does not explain (a routine)."""
        name = recognition.name if recognition is not None else None
        mass = expected if expected is not None else (recognition.measured_mass if recognition else None)
        if self._nothing_arrived(gained, mass):
            with self.task.critical():
                where = yield from self._not_there(entry, bin_name, mass, unidentified_source)
            self.feedback_message = f"{name or 'unknown'} did not stay in {bin_name}: {where}"
            return came_unseen
        contradicted = expected is not None and abs(gained - expected) > self.task.policy.recheck_gain_kg
        if recognition is not None and (
                entry == self.task.state.UNKNOWN or recognition.measured_mass is None or contradicted):
            settled = self._identify_by_gain(entry, bin_name, recognition, gained)
            if contradicted and not settled and unidentified_source and entry != self.task.state.UNKNOWN:
                self._unname(entry, bin_name, gained, expected)
        lost = recognition.measured_mass if recognition is not None else None  # what the source lost in this pick
        missing = 0.0 if lost is None else lost - gained
        if missing * 1000.0 > self.task.policy.back_in_source_g:
            # the source lost more than arrived here: something else left it during this pick
            # (swept out by the carried object, or dropped from it); it is not in the source.
            # If this bin had gained as much before the object was let go, it fell in here.
            here = abs(came_unseen - missing) <= 2.0 * self.task.policy.by_weight_kg
            yield from account_unseen_change(self, -missing, landed=bin_name if here else None)
            if here:
                return 0.0
        return came_unseen

    def _sure(self, recognition) -> bool:
        """A name the tracker may be told: recognized with confidence."""
        return (recognition is not None and recognition.name is not None
                and recognition.confidence >= self.task.policy.ambiguous_confidence)

    def _source_lists_unidentified(self) -> bool:
        """The source lists objects it holds as unidentified (a stow's tote), or lists
        nothing: an unsure one can leave it as such. A source listing only names (a pick's
        bins) must lose a name. One that lists nothing had an object the tracker did not
        know of, so nothing says what it is: fault-mix seed 24242 emptied the tote's
        listing two objects early (a rider's weight, counted as gone, came back), and the
        last two, a tissue box and the wine glass, were tracked by guesses of 0.21 and 0.56
        (the glass as the mesh cup, which was not in the cell)."""
        state = self.task.state
        if state is None:
            return False
        return not state.contents.get(self.source()) or state.may_hold(self.source(), state.UNKNOWN)

    def _nothing_arrived(self, gained_kg: float, mass_kg: float | None) -> bool:
        """The destination gained (next to) nothing of an object of `mass_kg`."""
        little = self.task.policy.back_in_source_g / 1000.0
        return mass_kg is not None and gained_kg < min(little, self.task.policy.place_confirm_fraction * mass_kg)

    def _not_there(self, entry: str, bin_name: str, mass: float, unidentified_source: bool):
        """Where an object released over `bin_name` went, by the scales (a routine): the tracker
        entry moves back to the source (its scale is back at its reading before the pick, or
        cannot be read; as unidentified where the source lists its objects so), to the bin
        that gained its weight, or out of the cell."""
        state, now, source = self.task.state, self.task.clock.now(), self.source()
        grams, back = yield from weigh_source_against_before(self)
        where = source if back else (yield from landed_in(self, mass))
        if where is None and grams is None:
            where = source  # the source cannot be weighed: the likeliest place, and it is looked at next
        if where == source and unidentified_source and entry != state.UNKNOWN:
            # back among the source's unidentified objects: its next pick names it afresh
            state.move(entry, bin_name, source, now)
            state.rename(source, entry, state.UNKNOWN, now)
        elif where is not None and where != bin_name:
            state.move(entry, bin_name, where, now)
        else:
            state.remove(bin_name, entry, now)
            state.note_unplaced([entry], mass, bin_name, now)
            where = None
        state.touch(source, now)
        self.task.emit("not_placed", bin=bin_name, item=entry, found_in=where)
        if where is None:
            return "in no bin of the cell (no scale gained it)"
        if where != source:
            return f"in {where} (by its scale)"
        return f"back in {where} " + ("(by its scale)" if grams is not None else "(assumed: its scale gave no reading)")

    def _identify_by_gain(self, entry: str, bin_name: str, recognition, gained_kg: float) -> bool:
        """Name an object recognized without confidence or weight, or against the destination's
        scale, by the destination's gain together with what the cameras saw; the tracker entry
        is renamed when that is at least `policy.rename_confidence` sure, else it keeps what it
        was told. True when the gain settles the name (renamed, or the same name that sure)."""
        masses = self.candidate_masses()
        result = identify(recognition.visual_distance, gained_kg, masses,
                          visual_temperature=self.task.recognizer.temperature)
        if result.name is None or result.confidence < self.task.policy.rename_confidence:
            return False  # a second opinion overrides the first only when it is clearly better founded
        if result.name == entry:
            return True
        self.task.state.rename(bin_name, entry, result.name, self.task.clock.now())
        self.task.emit("identified", bin=bin_name, was=entry, name=result.name,
                       confidence=round(float(result.confidence), 4), by="destination scale")
        return True

    def _unname(self, entry: str, bin_name: str, gained_kg: float, expected_kg: float) -> None:
        """The destination's scale weighed the object that arrived, and it is not what it was
        named (more than `policy.recheck_gain_kg` off the name's catalog mass; a right name is
        within a few grams), while its gain names nothing surely: it is tracked as
        unidentified, which is true, rather than as a name the scale refutes (fault-mix seed
        19393: the toothbrushes, 68 g, named the 94 g mouse traps by a source weight 23 g too
        high, put the mouse traps in a bin's list while they had left the cell)."""
        state = self.task.state
        state.rename(bin_name, entry, state.UNKNOWN, self.task.clock.now())
        self.task.emit("unidentified", bin=bin_name, was=entry, gained_kg=round(gained_kg, 4),
                       expected_kg=round(expected_kg, 4), by="destination scale")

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
