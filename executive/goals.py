"""What a task wants: where to pick from, where each recognized item goes, when it is done.

The tree is the same loop for both ARC tasks (perceive, pick, recognize, place); the
goal is what differs, and it is policy, so it lives here beside the planner:

* `StowGoal`: everything in the source (the tote) goes into the storage bins, the
  planner choosing the bin; the task ends when perception finds the source empty.
* `PickGoal`: the ordered items go from the storage bins into their order's box. The
  next bin to pick from is the one the state tracker says holds the most wanted
  items; an object picked by mistake is returned to another storage bin (out of the
  way of the next try); the task ends when every ordered item is in its box.

Both answer from the state tracker (`executive.state`), never from the simulator.
"""
from __future__ import annotations

from collections.abc import Sequence

from executive.planner import Planner
from executive.state import UNKNOWN, StateTracker


class StowGoal:
    kind = "stow"

    def __init__(self, source: str, storage: Sequence[str], planner: Planner, state: StateTracker) -> None:
        self.source, self.storage, self.planner, self.state = source, list(storage), planner, state

    def next_source(self) -> str | None:
        return self.source

    def finished(self) -> str | None:
        return None  # a stow ends when perception finds the source empty

    def destination(self, item: str | None, source: str) -> str:
        return self.planner.choose_bin(self.storage)

    def wanted_in(self, location: str) -> list[str]:
        """Items to prefer when choosing what to grasp: any will do in a stow."""
        return []

    def candidates(self, location: str) -> list[str] | None:
        return candidates_in(self.state, location)

    def remaining(self) -> dict[str, str]:
        return {}


class PickGoal:
    kind = "pick"

    def __init__(self, targets: dict[str, str], storage: Sequence[str], planner: Planner,
                 state: StateTracker) -> None:
        """`targets`: ordered item -> the box location it must end up in."""
        self.targets, self.storage, self.planner, self.state = dict(targets), list(storage), planner, state

    def remaining(self) -> dict[str, str]:
        """Ordered items not yet in their box, with the box."""
        return {item: box for item, box in self.targets.items() if self.state.where(item) != box}

    def wanted_in(self, location: str) -> list[str]:
        return sorted(item for item in self.remaining() if self.state.where(item) == location)

    def next_source(self) -> str | None:
        """The storage bin holding the most wanted items (deployment order on ties); None when none does."""
        counts = {name: len(self.wanted_in(name)) for name in self.storage}
        best = max(self.storage, key=lambda n: (counts[n], -self.storage.index(n)), default=None)
        return best if best is not None and counts[best] > 0 else None

    def finished(self) -> str | None:
        left = self.remaining()
        if not left:
            return f"order fulfilled: {len(self.targets)} items in their boxes"
        if self.next_source() is None:
            return f"no storage bin holds the {len(left)} remaining ordered items: {sorted(left)}"
        return None

    def destination(self, item: str | None, source: str) -> str:
        """A wanted item's box; anything else back into another storage bin (else the same one)."""
        box = self.remaining().get(item) if item is not None else None
        if box is not None:
            return box
        others = [n for n in self.storage if n != source and not self.wanted_in(n)] or \
                 [n for n in self.storage if n != source] or [source]
        return self.planner.choose_bin(others)

    def candidates(self, location: str) -> list[str] | None:
        return candidates_in(self.state, location)


def candidates_in(state: StateTracker, location: str) -> list[str] | None:
    """What an object picked from `location` can be: its listed items, or anything when it
    holds unknowns (None: no restriction)."""
    items = state.contents.get(location)
    if items is None or UNKNOWN in items:
        return None
    return sorted(set(items))
