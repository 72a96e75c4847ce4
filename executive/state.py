"""What is where: the paper's state tracker, checked against the scales.

Each location holds a list of item names. The tree reports what it did (`move`,
`add`, `remove`, `touch`); every change records the scale deltas it expects, and
`check` compares them with what the scales measured, so a drop, a double pick or a
mis-recognition shows up as a discrepancy rather than a silent wrong inventory.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import ClassVar

UNKNOWN = "unknown"


@dataclass(frozen=True)
class Change:
    op: str  # "add", "remove", "move", "rename", "touch"
    item: str
    source: str | None
    target: str | None
    time: float


@dataclass(frozen=True)
class Discrepancy:
    location: str
    expected_kg: float
    measured_kg: float
    change: Change

    @property
    def error_kg(self) -> float:
        return self.measured_kg - self.expected_kg


@dataclass(frozen=True)
class Unplaced:
    """Objects that left `source` unseen for no location any scale could name at the time
    (`entries`, weighing `kg` together): perhaps out of the cell, perhaps onto a bin whose
    scale had not settled or that gained it later (it lay across a wall). A later
    unexplained gain that weighs as much finds them (`claim_unplaced`)."""

    entries: tuple[str, ...]
    kg: float
    source: str
    time: float


@dataclass(frozen=True)
class Arrival:
    """`location`'s scale gained `kg` that no placement, drop or loss elsewhere explained
    when it was weighed (an object knocked in from a neighbouring container during a
    transfer, before that container was weighed again). A later loss that weighs as much
    finds it (`claim_arrival`)."""

    location: str
    kg: float
    time: float


@dataclass
class StateTracker:
    UNKNOWN: ClassVar[str] = UNKNOWN  # the entry for one unidentified object (for the tree, which sees no executive)

    contents: dict[str, list[str]]
    masses: dict[str, float] = field(default_factory=dict)  # catalog weights, kg
    tolerance_kg: float = 0.01
    log: list[Change] = field(default_factory=list)
    discrepancies: list[Discrepancy] = field(default_factory=list)
    touched: set[str] = field(default_factory=set)  # locations whose contents may have shifted
    weighed: dict[str, float] = field(default_factory=dict)  # each location's last scale reading the tree noted, kg
    unplaced: list[Unplaced] = field(default_factory=list)  # what left for no known location, newest last
    arrivals: list[Arrival] = field(default_factory=list)  # gains from no known location, newest last

    @classmethod
    def for_locations(cls, locations, initial: dict[str, list[str]] | None = None,
                      masses: dict[str, float] | None = None) -> "StateTracker":
        contents = {name: list((initial or {}).get(name, [])) for name in locations}
        return cls(contents, dict(masses or {}))

    def _location(self, name: str) -> list[str]:
        if name not in self.contents:
            raise KeyError(f"unknown location {name!r}; locations are {sorted(self.contents)}")
        return self.contents[name]

    def where(self, item: str) -> str | None:
        for loc, items in self.contents.items():
            if item in items:
                return loc
        return None

    def may_hold(self, location: str, item: str) -> bool:
        """Whether `item` can be in `location` as tracked: listed there by name, or the
        location lists an unidentified object it may be (a stow's source lists only how
        many objects it holds)."""
        items = self._location(location)
        return item in items or UNKNOWN in items

    def add(self, location: str, item: str, time: float = 0.0) -> Change:
        self._location(location).append(item)
        return self._logged(Change("add", item, None, location, time))

    def remove(self, location: str, item: str, time: float = 0.0) -> Change:
        items = self._location(location)
        if item in items:
            items.remove(item)
        elif UNKNOWN in items:
            items.remove(UNKNOWN)
        else:
            raise KeyError(f"{item!r} is not in {location!r} (it holds {items})")
        return self._logged(Change("remove", item, location, None, time))

    def move(self, item: str, source: str, target: str, time: float = 0.0) -> Change:
        """`item` left `source` for `target`. An item the tracker did not know in the
        source (a novel object of a stow) is taken as one of its unknowns if it has any."""
        items = self._location(source)
        if item in items:
            items.remove(item)
        elif UNKNOWN in items:
            items.remove(UNKNOWN)
        self._location(target).append(item)
        return self._logged(Change("move", item, source, target, time))

    def rename(self, location: str, old: str, new: str, time: float = 0.0) -> Change:
        """An object tracked as `old` in `location` is `new` (identified later, by a scale)."""
        items = self._location(location)
        if old not in items:
            raise KeyError(f"{old!r} is not in {location!r} (it holds {items})")
        items[items.index(old)] = new
        return self._logged(Change("rename", new, location, location, time))

    def touch(self, location: str, time: float = 0.0) -> Change:
        """Something in `location` may have moved (a failed grasp pushed it)."""
        self._location(location)
        self.touched.add(location)
        return self._logged(Change("touch", "", location, location, time))

    def _logged(self, change: Change) -> Change:
        self.log.append(change)
        return change

    def check(self, change: Change, measured: dict[str, float]) -> list[Discrepancy]:
        """Compare the scale deltas (kg, per location) measured over `change` with its expectation."""
        mass = self.masses.get(change.item)
        if mass is None or change.op in ("touch", "rename"):
            return []
        expected = {}
        if change.source is not None:
            expected[change.source] = -mass
        if change.target is not None:
            expected[change.target] = expected.get(change.target, 0.0) + mass
        found = []
        for loc, exp in expected.items():
            if loc in measured and abs(measured[loc] - exp) > self.tolerance_kg:
                found.append(Discrepancy(loc, exp, measured[loc], change))
        self.discrepancies.extend(found)
        return found

    def expected_kg(self, location: str) -> float | None:
        """What a tared scale under `location` should read, kg (None if an item's mass is unknown)."""
        items = self._location(location)
        if any(i not in self.masses for i in items):
            return None
        return float(sum(self.masses[i] for i in items))

    def note_reading(self, location: str, kg: float) -> None:
        """What `location`'s scale read after the tree's last change there."""
        self._location(location)
        self.weighed[location] = float(kg)

    def forget_reading(self, location: str) -> None:
        """`location` changed without a reading to note: its last noted one no longer holds."""
        self._location(location)
        self.weighed.pop(location, None)

    def baseline_kg(self, location: str) -> float | None:
        """What `location`'s scale should read now: the last reading noted after the tree's
        last change there, else the catalog masses of what it holds. The reading first: an
        object that came in unseen before it (fault-mix seed 29393, adjacent bins: the
        index cards, fallen into bin-a) would make every later arrival there look 100 g
        too heavy against the catalog sum, and nothing more would be found landing there."""
        if location in self.weighed:
            return self.weighed[location]
        return self.expected_kg(location)

    def note_unplaced(self, entries, kg: float, source: str, time: float = 0.0) -> None:
        """`entries` (already removed from `source`) left for no location a scale named,
        weighing `kg` together."""
        if entries:
            self.unplaced.append(Unplaced(tuple(entries), float(kg), source, time))

    def claim_unplaced(self, kg: float, tolerance_kg: float) -> Unplaced | None:
        """The unplaced group that an unexplained gain of `kg` most likely is: the one whose
        weight is nearest it, within `tolerance_kg` (the newest of equals); it is no longer
        unplaced. None when none is that close."""
        return _pop_nearest(self.unplaced, kg, tolerance_kg)

    def note_arrival(self, location: str, kg: float, time: float = 0.0) -> None:
        """`location`'s scale gained `kg` that nothing the tracker knows explains."""
        self._location(location)
        self.arrivals.append(Arrival(location, float(kg), time))

    def claim_arrival(self, kg: float, tolerance_kg: float, besides: str | None = None) -> Arrival | None:
        """The unexplained arrival (at a location other than `besides`) that a loss of `kg`
        most likely went to, as `claim_unplaced` chooses; it is explained now."""
        return _pop_nearest(self.arrivals, kg, tolerance_kg, lambda a: a.location != besides)

    def snapshot(self) -> dict[str, list[str]]:
        return {loc: sorted(items) for loc, items in self.contents.items()}


def _pop_nearest(records: list, kg: float, tolerance_kg: float, allowed=lambda record: True):
    """Remove and return the record of `records` (each with a `kg`) nearest `kg`, within
    `tolerance_kg`, the newest of equals; None when none is that close."""
    near = [(abs(r.kg - kg), -i) for i, r in enumerate(records) if allowed(r) and abs(r.kg - kg) <= tolerance_kg]
    if not near:
        return None
    return records.pop(-min(near)[1])


def matches_truth(tracked: dict[str, list[str]], actual: dict[str, list[str]]) -> bool:
    """The tracker says nothing false: every location holds as many objects as it lists,
    and each item it names is there (an `unknown` entry stands for one unidentified
    object, wherever it really is)."""
    for location in set(tracked) | set(actual):
        listed, there = list(tracked.get(location, [])), Counter(actual.get(location, []))
        if len(listed) != sum(there.values()):
            return False
        named = Counter(item for item in listed if item != UNKNOWN)
        if any(there[item] < n for item, n in named.items()):
            return False
    return True
