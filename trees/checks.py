"""Checks in transfer: is the object still held, is it one object? (issue: failure recovery)

    still holding?   vacuum or grip lost on the way: the object dropped. The source scale says
                     whether it fell back into the source; either way the tree perceives
                     again next tick, and the state tracker marks the source touched.
    single pick?     the measured weight is well above the recognized item's (the
                     recognizer flags a double pick): put everything back into the source.

Both FAIL the attempt, so the next tick starts over from a fresh capture.
"""
from __future__ import annotations

from py_trees.common import Status

from trees.base import TaskBehaviour
from trees.by_weight import entries_by_weight
from trees.tools import holding, let_go_over_a_location, put_back, rise_to_travel_height



def report_drop(behaviour: TaskBehaviour, name: str | None = None, where: str | None = None,
                name_by_weight: bool = True):
    """The tool lost its object: release the tool, say where the source scale puts it, tell
    the tracker; returns the feedback line (a routine, run as one critical stretch: a
    stop waits for the tracker to be told). The arm goes home first: the next capture needs
    it there, and by then what fell has come to rest where a scale can weigh it.

    Back in the source (its scale is back at its reading before the pick): the source is
    touched. Not back: the item (`name`, or, when not given and `name_by_weight`, the one
    candidate whose weight matches what the source lost) moves to the location whose scale
    gained its weight, or, when no scale did, leaves the source in the tracker (it fell
    outside every bin). Where the source lists the object as unidentified (a stow's tote
    lists only how many it holds) one of those entries moves or leaves; an object named by
    neither leaves an unidentified entry, so the source lists what it really holds.
    """
    task = behaviour.task
    with task.critical():
        return (yield from _report_drop(behaviour, name, where, name_by_weight))


def weigh_source_against_before(behaviour: TaskBehaviour):
    """The source scale now (grams) and whether it is back at its reading before the pick
    (within `policy.back_in_source_g`); (None, None) without a scale, a reading before the
    pick, or a reading now. A routine: `grams, back = yield from weigh_source_against_before(b)`."""
    scale, before = behaviour.task.cell.scale_of(behaviour.source()), behaviour.read("source_grams_before")
    if scale is None or before is None:
        return None, None
    now = yield from behaviour.weigh(scale)
    note_source_reading(behaviour, now)  # the caller tells the tracker what this reading means
    if now is None:
        return None, None
    return now, abs(before - now) <= behaviour.task.policy.back_in_source_g


def assume_source_as_before(behaviour: TaskBehaviour) -> None:
    """The source scale gave no reading after an object was let go over the source or lost
    from the tool, and the tree goes on as if the source held what it did before the pick:
    its reading then is what the next capture's reading is checked against
    (`reconcile_source`), so that an object that went elsewhere unweighed (the marbles,
    carried out on top of a double pick whose put-back the scale could not confirm) is
    found missing there instead of listed in the source for good."""
    before = behaviour.read("source_grams_before")
    if before is not None:
        note_source_reading(behaviour, before)


def note_source_reading(behaviour: TaskBehaviour, grams: float | None) -> None:
    """The source scale's reading once the tree has accounted for what it did there (None:
    the source may have changed unweighed). `reconcile_source` compares the next capture's
    reading with it."""
    note_reading(behaviour, behaviour.source(), grams)


def note_reading(behaviour: TaskBehaviour, location: str, grams: float | None) -> None:
    """`location`'s scale reading (grams) once the tree has accounted for what it did there,
    for `reconcile_location` to compare the next one with; None forgets the last one (the
    location may have changed unweighed)."""
    state = behaviour.task.state
    if state is None:
        return
    if grams is None:
        state.forget_reading(location)
    else:
        state.note_reading(location, grams / 1000.0)


def reconcile_source(behaviour: TaskBehaviour, grams: float | None):
    """The source scale at a capture against the reading the tree last accounted for: more
    than `policy.back_in_source_g` lost means objects left the source unseen (a failed
    grasp pushed one over the wall, a carried object knocked one out or carried riders
    out); more gained, one came in unseen. The tracker is told as for a drop: the entries
    whose weights add up to the loss (`what_left`) move to the location whose scale gained
    it, or leave the source for no location; a gain adds an unidentified entry, taken from
    the location whose scale lost it. An `unseen_change` event says so. A routine."""
    yield from reconcile_location(behaviour, behaviour.source(), grams)


def reconcile_location(behaviour: TaskBehaviour, location: str, grams: float | None, gains: bool = True):
    """`location`'s scale reading `grams` against the one the tree last noted there, as
    `reconcile_source` says; with `gains` False only a loss is accounted (a storage bin
    weighed before a placement: what came into it is left to the placement, which knows
    what the source lost in the pick; a gain it cannot attribute is not tracked). The
    reading is noted either way. Returns the change (kg) since the last noted reading, None
    without one of the two. A routine."""
    task, state = behaviour.task, behaviour.task.state
    last = state.weighed.get(location) if state is not None else None
    note_reading(behaviour, location, grams)
    if last is None or grams is None:
        return None
    change_kg = grams / 1000.0 - last
    if abs(change_kg) * 1000.0 > task.policy.back_in_source_g and (change_kg < 0 or gains):
        yield from account_unseen_change(behaviour, change_kg, location)
    return change_kg


def account_unseen_change(behaviour: TaskBehaviour, change_kg: float, location: str | None = None,
                          landed: str | None = None):
    """`location` (the source by default) changed by `change_kg` that no pick, put-back or
    drop explains (negative: lost): tell the tracker, as `reconcile_source` says, and emit
    an `unseen_change` event. `landed`: where a loss is known to have gone (else the scales
    are asked). A routine."""
    with behaviour.task.critical():  # the tracker is told all of it or none
        yield from _account_unseen_change(behaviour, change_kg, location or behaviour.source(), landed)


def _account_unseen_change(behaviour: TaskBehaviour, change_kg: float, location: str, landed: str | None):
    task = behaviour.task
    state, now = task.state, task.clock.now()
    state.touch(location, now)
    if change_kg < 0:
        parts = yield from share_out_loss(behaviour, location, -change_kg, landed)
    else:
        parts = [(yield from _account_gain(behaviour, location, change_kg, landed, now))]
    task.emit("unseen_change", location=location, change_g=round(change_kg * 1000.0, 1), **_said(parts))


def _account_gain(behaviour: TaskBehaviour, location: str, gained_kg: float, other: str | None, now: float):
    """`location` gained `gained_kg` unseen: the entries that weigh it move from `other`, or
    from the location whose scale lost it; else what left some location for none the
    scales could name and weighs as much (`StateTracker.claim_unplaced`) is here; else one
    unidentified object came in. Returns (entries, the location they came from) (a routine)."""
    state = behaviour.task.state
    if other is None:  # the location whose scale lost as much
        other = yield from landed_in(behaviour, -gained_kg, besides=location)
    if other is not None:
        entries = [e for e in what_left(behaviour, other, gained_kg) if state.may_hold(other, e)]
        for entry in entries:
            state.move(entry, other, location, now)
        if entries:
            return entries, other
    claimed = _claim_unplaced(behaviour, location, gained_kg, now)
    if claimed is None:
        state.add(location, state.UNKNOWN, now)
        return [state.UNKNOWN], (other if other != location else None)
    return list(claimed.entries), (claimed.source if claimed.source != location else None)


def _claim_unplaced(behaviour: TaskBehaviour, location: str, kg: float, now: float):
    """What left some location earlier for none the scales could name and weighs `kg`
    (`StateTracker.claim_unplaced`, within twice `policy.by_weight_kg`), listed at
    `location` now; the claimed group, or None."""
    state = behaviour.task.state
    claimed = state.claim_unplaced(kg, 2.0 * behaviour.task.policy.by_weight_kg)
    for entry in claimed.entries if claimed is not None else ():
        state.add(location, entry, now)
    return claimed


def share_out_loss(behaviour: TaskBehaviour, location: str, lost_kg: float, landed: str | None = None):
    """`lost_kg` left `location` and no placement took it: tell the tracker where it went.
    Into `landed` when the caller knows; else into the location whose scale gained all of
    it (`landed_in`), or that gained as much unexplained since (`StateTracker.claim_arrival`:
    knocked in during a transfer, weighed there before the source was); else each location
    whose scale gained a part takes the entries that weigh that part (a double pick let go
    over the tote's wall: the index cards fell into the adjacent bin, the spray bottle to
    the floor) and the rest leaves for no location, kept as unplaced for a later gain to
    find (`StateTracker.note_unplaced`). The entries are those of `location` that weigh
    each share (`what_left`). Returns [(entries, location or None)], one per share (a
    routine)."""
    task, state = behaviour.task, behaviour.task.state
    now, tolerance = task.clock.now(), task.policy.by_weight_kg
    changes = {}
    if landed is None:  # the scales read once: until one gained all of it, else every one
        landed, changes = yield from _gained_all(behaviour, lost_kg, besides=location)
    if landed is None:
        arrival = state.claim_arrival(lost_kg, 2.0 * tolerance, besides=location)
        landed = arrival.location if arrival is not None else None
    if landed is not None:
        return [(_take(behaviour, location, lost_kg, landed, now), landed)]
    parts, rest = [], lost_kg
    for loc, gain in sorted(changes.items(), key=lambda item: -item[1]):
        if gain * 1000.0 <= task.policy.back_in_source_g or gain > rest + tolerance:
            continue
        _note_change(state, loc, gain)  # before the entries move in: they may have no catalog mass
        parts.append((_take(behaviour, location, gain, loc, now), loc))
        rest -= gain
    if not parts or rest * 1000.0 > task.policy.back_in_source_g:
        gone = _take(behaviour, location, rest, None, now)
        state.note_unplaced(gone or [state.UNKNOWN], rest, location, now)  # an object left, listed or not
        parts.append((gone, None))
    return parts


def _take(behaviour: TaskBehaviour, location: str, kg: float, where: str | None, now: float) -> list[str]:
    """The entries of `location` that weigh `kg` leave it, for `where` (None: no location).
    Where `location` lists none that do, its list was short (fault-mix seed 29393, adjacent
    bins: the spray bottle, fallen beside the tote, was picked from there and took one of
    the tote's entries with it), and the scales still say an object went to `where`: it is
    listed there as unidentified."""
    state = behaviour.task.state
    entries = [e for e in what_left(behaviour, location, kg) if state.may_hold(location, e)]
    for entry in entries:
        _leave(state, entry, location, where, now)
    if not entries and where is not None:
        state.add(where, state.UNKNOWN, now)
        entries = [state.UNKNOWN]
    return entries


def _said(parts) -> dict:
    """An event's fields for where entries went: `item`/`items` and, where one location took
    them all, `other`; several shares give `found_in`, one location (or None) per entry."""
    entries = [e for part, _ in parts for e in part]
    said = {"item": entries[0]} if len(entries) == 1 else {"items": entries}
    places = {where for _, where in parts}
    if len(places) == 1:
        where = places.pop()
        return {**said, **({"other": where} if where is not None else {})}
    return {**said, "found_in": _found_in(parts)}


def _found_in(parts) -> list[str | None]:
    """Where each entry of `parts` ([(entries, location or None)]) went, one per entry."""
    return [where for part, where in parts for _ in part]


def account_arrival(behaviour: TaskBehaviour, location: str, kg: float) -> None:
    """`location` gained `kg` that nothing the tree did explains (a destination weighed before
    a placement): what left a location earlier for none the scales could name and weighs as
    much (`StateTracker.claim_unplaced`: it lay across the wall, or fell after the source was
    weighed) is listed here, with an `unseen_change` event; else the gain is kept for a later
    loss to find (`StateTracker.note_arrival`: knocked in during a transfer, before the tote
    is weighed again). Nothing under `policy.back_in_source_g`."""
    task = behaviour.task
    state = task.state
    if state is None or kg * 1000.0 <= task.policy.back_in_source_g:
        return
    now = task.clock.now()
    claimed = _claim_unplaced(behaviour, location, kg, now)
    if claimed is None:
        state.note_arrival(location, kg, now)
        return
    task.emit("unseen_change", location=location, change_g=round(kg * 1000.0, 1),
              **_said([(list(claimed.entries), claimed.source)]))


def account_listed_but_gone(behaviour: TaskBehaviour, grams: float):
    """The source is empty to the cameras and its scale reads `grams` (no more than
    `policy.back_in_source_g`), and the tracker still lists entries there (an object that
    went out with another, unweighed): each that would weigh more than the scale reads
    (by `policy.by_weight_kg`; an unidentified one as the lightest catalog item tracked
    nowhere) is elsewhere. A named one moves to the location whose scale reads its weight
    more than the tracker expects there (`landed_in`); the rest leave the source for no
    location. A `not_there` event says which, and where they were found. A routine."""
    task, source = behaviour.task, behaviour.source()
    state = task.state
    listed = list(state.contents.get(source, [])) if state is not None else []
    lightest_unknown = min(_untracked_masses(task) or task.masses.values(), default=0.0)
    heavy = grams / 1000.0 + task.policy.by_weight_kg
    gone = [e for e in listed if task.masses.get(e, lightest_unknown) > heavy]
    if not gone:
        return
    found = []
    with task.critical():
        now = task.clock.now()
        for entry in gone:
            mass = task.masses.get(entry)
            other = (yield from landed_in(behaviour, mass)) if mass is not None else None
            _leave(state, entry, source, other, now)
            if other is None and mass is not None:
                state.note_unplaced([entry], mass, source, now)
            found.append(other)
    task.emit("not_there", location=source, items=gone, found_in=found)


def what_left(behaviour: TaskBehaviour, location: str, lost_kg: float) -> list[str]:
    """The tracker entries of `location` that `lost_kg` leaving it most simply is
    (`trees.by_weight.entries_by_weight`: the fewest objects whose catalog weights add up
    to it within `policy.by_weight_kg`; an unidentified entry may be any catalog item the
    tracker has nowhere by name)."""
    task = behaviour.task
    return entries_by_weight(task.state.contents.get(location, []), task.masses, _untracked_masses(task), lost_kg,
                             task.policy.by_weight_kg)


def _untracked_masses(task) -> list[float]:
    """Catalog masses of the items the tracker has nowhere by name: what an unidentified
    entry may be."""
    state = task.state
    if state is None:
        return []
    return [m for n, m in task.masses.items() if state.where(n) is None]


def _leave(state, entry: str, location: str, other: str | None, time: float) -> None:
    """`entry` left `location`: for `other` when a scale says where, else for no location."""
    if other is not None:
        state.move(entry, location, other, time)
    else:
        state.remove(location, entry, time)


def still_in_source(behaviour: TaskBehaviour, grams: float | None) -> list[str]:
    """What says the source still holds something, in words: its scale reading `grams`
    more than `policy.back_in_source_g`, the tracker listing entries there. Empty when
    neither does, or neither is known."""
    state = behaviour.task.state
    listed = len(state.contents.get(behaviour.source(), [])) if state is not None else 0
    said = []
    if grams is not None and grams > behaviour.task.policy.back_in_source_g:
        said.append(f"its scale reads {grams:.0f} g")
    if listed:
        said.append(f"the tracker lists {listed} there")
    return said


def check_source_after_release(behaviour: TaskBehaviour, where: str):
    """After an object was let go over the source, or slipped from the tool above it: the
    source scale should be back at its reading before the pick. When it is not (the object
    bounced over the wall, or pushed another one out), that is a drop, and the tracker is
    told as for one (`report_drop`). A routine; the next capture sees the rest."""
    _, back = yield from weigh_source_against_before(behaviour)
    if back is False:
        yield from report_drop(behaviour, None, where=where)
    elif back is None:
        assume_source_as_before(behaviour)


def put_back_and_check(behaviour: TaskBehaviour, reason: str, where: str, **event):
    """Put what the tool holds back into the source, say so (a `put_back` event with
    `reason` and `event`), and check with the source scale that it is there
    (`check_source_after_release`, the drop said to be `where`). A routine."""
    source = behaviour.source()
    yield from put_back(behaviour.task.cell, source, behaviour.task.motion)
    behaviour.task.emit("put_back", location=source, reason=reason, **event)
    yield from check_source_after_release(behaviour, where=where)


def _report_drop(behaviour: TaskBehaviour, name: str | None, where: str | None, name_by_weight: bool):
    task = behaviour.task
    cell = task.cell
    yield from let_go_over_a_location(cell, behaviour.source(), task.motion)
    yield from rise_to_travel_height(cell, task.motion)
    yield cell.arm.start_home()  # out of the way, and by then what fell has landed on a scale
    source = behaviour.source()
    by_weight = False
    now, back = yield from weigh_source_against_before(behaviour)
    if back is None:  # unweighed: the tracker keeps it in the source, the next capture checks that
        assume_source_as_before(behaviour)
    came_in_kg = 0.0
    if back is False:
        lost_kg = (behaviour.read("source_grams_before") - now) / 1000.0
        if lost_kg < 0:  # heavier than before the pick: what was held is back, and more came in
            back, came_in_kg = True, -lost_kg
        elif name is None and name_by_weight:
            name, by_weight = _by_weight(behaviour, lost_kg), True
    state = task.state
    landed, shares = None, []
    if state is not None:
        at = task.clock.now()
        state.touch(source, at)
        if came_in_kg:  # fault-mix seed 31717: the socks pulled out of bin-b by a put-back
            yield from _account_unseen_change(behaviour, came_in_kg, source, None)
        if back is False and name is not None and state.may_hold(source, name):
            mass = state.masses.get(name)
            landed = (yield from landed_in(behaviour, mass)) if mass is not None else None
            _leave(state, name, source, landed, at)  # into the bin whose scale gained it, or out
            if landed is None:
                state.note_unplaced([name], lost_kg if mass is None else mass, source, at)
        elif back is False and name is None:  # the entries that weigh what the source lost, wherever it went
            shares = yield from share_out_loss(behaviour, source, lost_kg)
            landed = shares[0][1] if len(shares) == 1 else None
    extra = {"where": where} if where else {}
    if landed is not None:
        extra["landed_in"] = landed
    if len(shares) > 1:
        extra["found_in"] = _found_in(shares)
    task.emit("dropped", back_in_source=back, name=name, **extra)
    if len(shares) > 1:
        found = ", ".join(f"{len(part)} into {place} (by its scale)" for part, place in shares if place)
        return f"objects dropped {where or 'in transfer'}: {found}, the rest out of every bin"
    if landed is not None:
        return f"{name} dropped {where or 'in transfer'}, into {landed} (by its scale)"
    if where:
        return f"{name or 'the object'} dropped {where}"
    told = {True: "it fell back into the source", False: "it is not back in the source",
            None: "no scale says where"}[back]
    return f"object dropped in transfer: {told}" + (f" ({name}, by weight)" if name and by_weight else "")


def landed_in(behaviour: TaskBehaviour, mass: float, besides: str | None = None):
    """The location other than the source (and `besides`) whose scale reads `mass` kg more
    than the tracker expects there (`StateTracker.baseline_kg`: its last noted reading);
    that reading is noted. None when none does (a routine)."""
    loc, _ = yield from _gained_all(behaviour, mass, besides)
    return loc


def _gained_all(behaviour: TaskBehaviour, kg: float, besides: str | None = None):
    """`landed_in`, with what the scales read: (the location, or None; each location's
    change, `changes_elsewhere`) (a routine)."""
    task = behaviour.task
    changes = yield from changes_elsewhere(behaviour, besides, stop_at=kg)
    loc = _changed_by(changes, kg, task.policy.by_weight_kg)
    if loc is not None:
        _note_change(task.state, loc, changes[loc])
    return loc, changes


def _changed_by(changes: dict[str, float], kg: float, tolerance_kg: float) -> str | None:
    """The first location of `changes` whose change is `kg` within `tolerance_kg`."""
    return next((loc for loc, change in changes.items() if abs(change - kg) <= tolerance_kg), None)


def _note_change(state, location: str, change_kg: float) -> None:
    """`location`'s scale change since its baseline is accounted for: the reading it gave
    (baseline + change) is what the next change there is measured from."""
    state.note_reading(location, state.baseline_kg(location) + change_kg)


def changes_elsewhere(behaviour: TaskBehaviour, besides: str | None = None, stop_at: float | None = None):
    """What each location with a scale, other than the source and `besides`, reads more
    (negative: less) than the tracker expects there (`StateTracker.baseline_kg`), kg; read
    in the cell's order, stopping after one that changed by `stop_at` (within
    `policy.by_weight_kg`). A routine."""
    task = behaviour.task
    changes = {}
    for loc in task.cell.locations:
        scale = task.cell.scale_of(loc)
        expected = task.state.baseline_kg(loc) if loc not in (behaviour.source(), besides) else None
        if scale is None or expected is None:
            continue
        grams = yield from behaviour.weigh(scale)
        if grams is None:
            continue
        changes[loc] = grams / 1000.0 - expected
        if stop_at is not None and abs(changes[loc] - stop_at) <= task.policy.by_weight_kg:
            break
    return changes


def _by_weight(behaviour: TaskBehaviour, lost_kg: float, masses: dict[str, float] | None = None) -> str | None:
    """Which item the source is missing, if its weight says so unambiguously: the one
    candidate (of `masses`, default the source's candidates) within `policy.by_weight_kg`
    of what the source lost."""
    masses = behaviour.candidate_masses() if masses is None else masses
    near = [n for n, m in masses.items() if abs(m - lost_kg) <= behaviour.task.policy.by_weight_kg]
    return near[0] if len(near) == 1 else None


class StillHolding(TaskBehaviour):
    READS = ("source_grams_before",)

    def step(self):
        if holding(self.task.cell):
            return Status.SUCCESS
        self.feedback_message = yield from report_drop(self)
        return Status.FAILURE


class SinglePick(TaskBehaviour):
    """A double pick: the recognizer says so (too heavy for what it looks like), or the
    weight is more than any item the source can hold weighs: put it all back (and check
    with the source scale that it all came back: what came up with it may have fallen
    elsewhere)."""

    READS = ("recognition", "source_grams_before")

    def step(self):
        result = self.read("recognition")
        if result is None or not (result.double_pick or self._heavier_than_any(result)):
            return Status.SUCCESS
        yield from put_back_and_check(self, "double pick", "when a double pick was put back",
                                      measured_kg=result.measured_mass, name=result.name)
        self.feedback_message = (f"double pick ({result.measured_mass * 1000:.0f} g for {result.name or 'unknown'}): "
                                 f"put back in {self.source()}")
        return Status.FAILURE

    def _heavier_than_any(self, result) -> bool:
        if result.name is not None or result.measured_mass is None:
            return False
        masses = self.candidate_masses().values()
        return bool(masses) and result.measured_mass > max(masses) + self.task.policy.heavier_than_any_kg
