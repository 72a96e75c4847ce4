"""The task planner: which proposal to try, which alternatives, where to place.

Policy lives here, not in behaviours (docs/architecture.md). The paper's heuristics,
each configurable in `[planner]`, all time from the injected clock:

- a proposal's score is scaled by gamma(primitive);
- suction first: during the first `suction_first_s` (3 minutes) of a task the grasp
  primitives get gamma `grasp_gamma_early` (0.5);
- a primitive that failed 2 or 3 times in the last `failure_window_s` (3 minutes) gets
  gamma 0.5, more than 3 times 0.25 (factors multiply with the suction-first one);
- after a failed attempt, proposals of the same primitive within `suppression_radius`
  (2 cm) of it score 0; after a suction attempt that leaked (the cup was on a surface
  and the vacuum rose, but not to a seal: a porous or perforated surface), suction
  proposals within `leak_suppression_radius` (6 cm: about an object) score 0. This
  last rule is pickfirst's, not the paper's: one object's material does not change
  from one spot to the next; for the same reason, suction proposals on a surface of the
  colour a leak was seen on have their score scaled by `leaky_look_factor` (0.2) for the
  rest of the task (`note_leak` / `leak_factor`: the tree looks the colours up);
- speed picking: the tree gets up to `alternatives` proposals at least
  `alternative_spacing` (3 cm) apart, to try in quick succession.

Every decision carries an explanation for the trace (scores, gammas, suppressions).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from executive.clock import Clock
from executive.config import PlannerConfig
from perception.surface_colour import same_colour

GRASP_PRIMITIVES = ("grasp-down", "flush-grasp")
SUCTION_PRIMITIVES = ("suction-down", "suction-side")
PLACE_GRID = (3, 2)  # drop points across and along a bin
LEAK = "leak"  # the reason of a suction attempt with contact and partial vacuum, but no seal


@dataclass(frozen=True)
class Attempt:
    time: float
    primitive: str
    position: tuple[float, float, float]
    success: bool
    reason: str = ""
    counts: bool = True  # a failure of the primitive for its re-weighting (a refusal before moving is not)


@dataclass
class Decision:
    """What the tree should try, best first, and why."""

    alternatives: list[Any]
    considered: int
    suppressed: int
    explanation: list[dict[str, Any]] = field(default_factory=list)
    gammas: dict[str, float] = field(default_factory=dict)  # per primitive among the proposals

    @property
    def empty(self) -> bool:
        return not self.alternatives


class Planner:
    def __init__(self, config: PlannerConfig, clock: Clock) -> None:
        self.config = config
        self.clock = clock
        self.started_at = clock.now()
        self.history: list[Attempt] = []  # physical attempts, successes and failures
        self.rejected: list[Attempt] = []  # proposals refused without moving (unsafe approach)
        self.leaky_colours: list[np.ndarray] = []  # Lab colours of surfaces a suction attempt leaked on
        self._placements: dict[str, int] = {}
        self._pile_tops: dict[str, dict[int, float]] = {}  # bin -> drop point -> z where the last drop touched

    # -- picking --------------------------------------------------------------------
    def suppressed(self, proposal: Any) -> bool:
        """True if a failed attempt of the same primitive lies within the suppression radius."""
        pos = np.asarray(proposal.position, dtype=float)
        suction = proposal.primitive in SUCTION_PRIMITIVES
        for a in self.history + self.rejected:
            if a.success:
                continue
            d = float(np.linalg.norm(pos - np.asarray(a.position)))
            if a.primitive == proposal.primitive and d < self.config.suppression_radius:
                return True
            if suction and a.reason == LEAK and d < self.config.leak_suppression_radius:
                return True
        return False

    def start_task(self) -> None:
        """A new task starts now: the suction-first window opens again."""
        self.started_at = self.clock.now()

    def recent_failures(self, primitive: str, now: float | None = None) -> int:
        now = self.clock.now() if now is None else now
        window = self.config.failure_window_s
        return sum(1 for a in self.history + self.rejected
                   if a.primitive == primitive and not a.success and a.counts and now - a.time <= window)

    def gamma(self, primitive: str, now: float | None = None) -> float:
        """The weight of a primitive now: suction first, then less of what keeps failing."""
        c = self.config
        now = self.clock.now() if now is None else now
        g = 1.0
        if primitive in GRASP_PRIMITIVES and now - self.started_at < c.suction_first_s:
            g *= c.grasp_gamma_early
        failures = self.recent_failures(primitive, now)
        if failures > 3:
            g *= c.gamma_after_more_than_3
        elif failures >= 2:
            g *= c.gamma_after_2_failures
        return g

    def decide(self, proposals: Sequence[Any]) -> Decision:
        """Weight by gamma, suppress near failures, pick alternatives spaced apart."""
        now = self.clock.now()
        gammas = {prim: self.gamma(prim, now) for prim in sorted({p.primitive for p in proposals})}
        scored = []
        suppressed = 0
        for prop in proposals:
            if self.suppressed(prop):
                suppressed += 1
                continue
            scored.append((float(prop.score) * gammas[prop.primitive], prop))
        scored.sort(key=lambda sp: -sp[0])
        chosen: list[tuple[float, Any]] = []
        for score, prop in scored:
            if score <= 0.0:
                break
            pos = np.asarray(prop.position, dtype=float)
            if all(np.linalg.norm(pos - np.asarray(c.position)) >= self.config.alternative_spacing
                   for _, c in chosen):
                chosen.append((score, prop))
            if len(chosen) >= self.config.alternatives:
                break
        explanation = [
            {"primitive": c.primitive, "score": round(float(c.score), 4), "gamma": round(gammas[c.primitive], 4),
             "weighted": round(w, 4), "position": [round(float(v), 4) for v in c.position]}
            for w, c in chosen
        ]
        return Decision([c for _, c in chosen], len(proposals), suppressed, explanation,
                        {k: round(v, 4) for k, v in gammas.items()})

    def record(self, proposal: Any, success: bool, reason: str = "") -> Attempt:
        """The outcome of a physical attempt: it feeds suppression (and the primitive's history)."""
        attempt = self._attempt(proposal, success, reason)
        self.history.append(attempt)
        return attempt

    def reject(self, proposal: Any, reason: str, blocked: bool = False) -> Attempt:
        """A proposal given up before it was tried: suppressed like a failure, but no attempt.

        `blocked`: the primitive set out and its descent was stopped on the way (something
        in the way, or on the tool itself): that is the primitive failing to reach its
        spot, and it counts towards the primitive's re-weighting like a failure; a refusal
        before moving (an unsafe path, no gripper) does not. Without this, jaws that
        something had caught on were blocked at every approach, each one suppressed only
        its spot, and grasps kept outranking 200 suction spots until the run stopped."""
        attempt = self._attempt(proposal, False, reason, counts=blocked)
        self.rejected.append(attempt)
        return attempt

    def _attempt(self, proposal: Any, success: bool, reason: str, counts: bool = True) -> Attempt:
        return Attempt(self.clock.now(), proposal.primitive,
                       tuple(float(v) for v in proposal.position), success, reason, counts)  # type: ignore[arg-type]

    # -- what leaked ---------------------------------------------------------------------
    def note_leak(self, colour: np.ndarray) -> None:
        """A suction attempt leaked on a surface of this colour (perception.surface_colour.patch_colour)."""
        self.leaky_colours.append(np.asarray(colour, dtype=float))

    def leak_factor(self, colour: np.ndarray) -> float:
        """The score factor of a suction spot of this colour: `leaky_look_factor` if it looks
        like a surface that leaked, else 1."""
        if any(same_colour(colour, c) for c in self.leaky_colours):
            return self.config.leaky_look_factor
        return 1.0

    # -- placing --------------------------------------------------------------------
    def choose_bin(self, storage: Sequence[str]) -> str:
        """The storage bin that has received the fewest objects (first on ties)."""
        if not storage:
            raise ValueError("no storage location to place in")
        return min(storage, key=lambda name: (self._placements.get(name, 0), list(storage).index(name)))

    def place_spot(self, center: Sequence[float], size: Sequence[float], index: int | None = None) -> np.ndarray:
        """Drop point `index` of a bin's 3 x 2 grid (`PLACE_GRID`; `place_index` says which).

        The grid spans the middle half of the bin (its outer spots a quarter of the bin
        from the walls): a large object hanging off the jaws then clears the walls.
        """
        n = index if index is not None else 0
        cols, rows = PLACE_GRID
        i, j = n % cols, (n // cols) % rows
        x = center[0] + (i - (cols - 1) / 2) * size[0] / (2 * (cols - 1))
        y = center[1] + (j - (rows - 1) / 2) * size[1] / (2 * (rows - 1))
        return np.array([x, y, center[2]])

    def placed(self, bin_name: str) -> int:
        """Note a placement; returns how many this bin had before."""
        before = self._placements.get(bin_name, 0)
        self._placements[bin_name] = before + 1
        return before

    def place_index(self, bin_name: str) -> int:
        """Note a placement in `bin_name`; returns which drop point to use: one nothing was
        dropped on yet (in turn), else the one whose last drop touched lowest. A pile that
        grows over the walls sheds what lands on it (a glass released on a pile 19 cm high
        in a bin of 12 cm walls rolled out of it), and objects differ in size, so taking
        the drop points in turn piled some spots high and left others low."""
        n = self.placed(bin_name)
        tops = self._pile_tops.get(bin_name, {})
        count = PLACE_GRID[0] * PLACE_GRID[1]
        return min(range(count), key=lambda i: (tops.get(i, -math.inf), (i - n) % count))

    def note_pile_top(self, bin_name: str, index: int, z: float) -> None:
        """Where (z, metres) the tool touched when it let go at drop point `index`."""
        self._pile_tops.setdefault(bin_name, {})[index] = float(z)
