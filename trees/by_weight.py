"""Which tracked objects a weight change is: the entries of a location whose catalog
masses add up to what its scale lost.

A scale under a bin says how much left it, not what or how many. When a lifted object
carries two riders out of the tote, or a tall pile sheds one object over a bin's wall,
the tracker must lose as many entries as objects left, and the right names where it
can. This module answers that from the masses alone, for `trees.checks`.
"""
from __future__ import annotations

from collections import Counter
from itertools import combinations
from math import sqrt
from typing import Mapping, Sequence

UNKNOWN = "unknown"  # the tracker's entry for one unidentified object (executive.state.UNKNOWN)
MAX_OBJECTS = 3  # more than this many objects leaving unseen at once is not looked for


def entries_by_weight(listed: Sequence[str], masses: Mapping[str, float], unknown_pool: Sequence[float],
                      lost_kg: float, tolerance_kg: float, max_objects: int = MAX_OBJECTS) -> list[str]:
    """The entries of `listed` (a location's tracked contents) that most simply explain
    `lost_kg` leaving it: the fewest objects whose masses add up to it within
    `tolerance_kg` (times the square root of their number: each mass is off by a little).

    A named entry weighs its catalog mass (`masses`); an unidentified one may weigh any of
    `unknown_pool` (the catalog items the tracker has nowhere by name). When every way
    that fits names the same entries, those are the answer (unidentified ones as
    `UNKNOWN`). When several do, the names all those ways share, and `UNKNOWN` entries for
    the rest as far as the location lists them: as many entries as objects unless the
    location names each candidate (then the count falls short rather than a name being
    guessed). Nothing fits: one `UNKNOWN` (an object of no catalog weight), or [] if the
    location lists none.
    """
    named = [n for n in listed if n != UNKNOWN and n in masses]
    unknowns = sum(1 for n in listed if n == UNKNOWN)
    for count in range(1, max_objects + 1):
        fits = _fits(named, masses, unknowns, unknown_pool, lost_kg, tolerance_kg * sqrt(count), count)
        if not fits:
            continue
        if len(fits) == 1:
            return sorted(next(iter(fits)))
        shared = Counter(next(iter(fits)))
        for way in fits:
            shared &= Counter(way)
        named_shared = [n for n in shared.elements() if n != UNKNOWN]
        return sorted(named_shared + [UNKNOWN] * min(count - len(named_shared), unknowns))
    return [UNKNOWN] if unknowns else []


def _fits(named: list[str], masses: Mapping[str, float], unknowns: int, pool: Sequence[float],
          lost_kg: float, tolerance_kg: float, count: int) -> set[tuple[str, ...]]:
    """Every way (a sorted tuple of entries) `count` objects from the location weigh `lost_kg`."""
    ways: set[tuple[str, ...]] = set()
    for from_named in range(min(count, len(named)), -1, -1):
        anonymous = count - from_named
        if anonymous > unknowns or anonymous > len(pool):
            continue
        for chosen in combinations(range(len(named)), from_named):
            rest = lost_kg - sum(masses[named[i]] for i in chosen)
            if _any_sum(pool, anonymous, rest, tolerance_kg):
                ways.add(tuple(sorted([named[i] for i in chosen] + [UNKNOWN] * anonymous)))
    return ways


def _any_sum(pool: Sequence[float], count: int, target_kg: float, tolerance_kg: float) -> bool:
    """Some `count` distinct masses of `pool` add up to `target_kg` within `tolerance_kg`."""
    if count == 0:
        return abs(target_kg) <= tolerance_kg
    return any(abs(sum(c) - target_kg) <= tolerance_kg for c in combinations(pool, count))
