"""Parallel-jaw labels by trying: the sim jaws (sim.jaws) at a heightmap cell and angle.

A trial at cell (col, row) and angle a (the direction the jaws close in, radians
counter-clockwise from world +x, as perception.grasp): the jaws, opened to the trial
width, are put over the cell's centre 2 cm above everything within 9 cm of it, turned
so that they close along a; a guarded descent (stops at the first contact) to 4 cm
below the top of what is under the cell (but no lower than 1 cm above the floor);
close; lift 5 cm.
Good when an object is still between the fingers after the lift and the fingers did
not close fully (gap > the gripper's `closed_below`). Reasons: "held", "empty" (the
fingers closed on nothing or it slipped out), "no-object" (something other than an
object is between the fingers).

Cells are sampled without looking at any prediction: uniformly among the cells whose
ray straight down meets an object, each with one of the 8 angles r x 22.5 degrees
(r < 8: a jaw at a and at a + 180 degrees is the same grasp). Most such attempts close
on nothing (9 % good on the ARC items), so a method's top picks rarely have a label;
`candidate` trials are drawn instead among the (cell, angle) pairs where the simulator's
own heightmap leaves the fingers room: the cell on an object stands at least `MIN_HILL`
above both finger footprints (`candidate_mask`). That is only where to try, a coarse
point test, not the baseline's planner (sim never imports perception); the verdict is
still the physical attempt's. Every trial starts from the settled scene (pybullet
restoreState), the jaws parked away from the bin.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.datagen.scene import Scene, ground_truth_heightmap
from sim.jaws import FINGER_SIZE
from sim.pb import p

N_ANGLES = 8  # jaw angles tried: r x 180 / 8 degrees
DEPTH = 0.04  # how far below the top under the cell the finger tips aim
FLOOR_CLEARANCE = 0.01
CLEARANCE = 0.02  # the jaws start this far above the highest point within their reach
REACH = 0.09  # metres from the centre: the open fingers' extent (5.5 cm + 1.2 cm, 3 cm along the jaw) and more
SPEED = 0.5  # m/s: 2 mm per physics step
LIFT = 0.05
CLOSE_STEPS = 90  # the fingers close fully in ~66 steps
OPEN_STEPS = 20
MIN_HILL = 0.02  # a candidate's cell stands this far above both finger footprints (metres)


@dataclass(frozen=True)
class GraspTrial:
    pixel: tuple[int, int]  # (col, row) heightmap cell
    angle: float  # radians, jaw-closing direction from +x
    width: float  # opening, metres
    good: bool
    reason: str
    body: int | None  # the object held, if any
    sampler: str = "uniform"  # how the cell was drawn: "uniform" or "candidate"


def jaw_orientation(angle: float) -> tuple[float, float, float, float]:
    """Quaternion of the jaws pointing down and closing along `angle` (their fingers slide
    along the tool's y axis, which the plain downward pose puts along world -y)."""
    return tuple(p.getQuaternionFromEuler([np.pi, 0.0, float(angle) - np.pi / 2]))  # type: ignore[return-value]


def try_grasp(scene: Scene, x: float, y: float, angle: float, width: float, top: float,
              clear_z: float) -> tuple[bool, str, int | None]:
    """One grasp at world (x, y) along `angle`; `top` = height of what is under it,
    `clear_z` = a height above everything. -> (good, reason, body held)."""
    world = scene.world
    p.restoreState(scene.state, physicsClientId=world.client)
    jaws = world.jaws
    q = jaw_orientation(angle)
    floor = scene.grid.z[0]
    jaws.teleport((x, y, clear_z), q)
    jaws.open(width, steps=OPEN_STEPS)  # restoreState keeps the fingers' positions, not their motor targets
    target = max(floor + FLOOR_CLEARANCE, floor + top - DEPTH)
    jaws.move((x, y, target), q, SPEED, True)
    jaws.close(steps=CLOSE_STEPS)
    jaws.move((x, y, jaws.position[2] + LIFT), q, SPEED, False)
    between = jaws.between_fingers()
    objects = scene.object_bodies()
    held = [b for b in between if b in objects]
    if jaws.width() > jaws.closed_below and held:
        return True, "held", int(held[0])
    return False, ("no-object" if between and not held else "empty"), None


def sample_cells(body_map: np.ndarray, bodies: set[int], n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) cells (col, row) and (k,) angle indices, k <= n: cells over objects, uniformly."""
    rows, cols = np.nonzero(np.isin(body_map, list(bodies)))
    pick = rng.choice(rows.size, size=min(int(n), rows.size), replace=False) if rows.size else np.zeros(0, int)
    angles = rng.integers(0, N_ANGLES, size=pick.size)
    return np.stack([cols[pick], rows[pick]], axis=1), angles


def candidate_mask(height: np.ndarray, on_object: np.ndarray, width: float, resolution: float) -> np.ndarray:
    """(N_ANGLES, rows, cols) bool: where jaws opened to `width` and closing along angle
    r x 22.5 degrees have room: the cell is on an object and stands at least `MIN_HILL`
    above the highest point of both finger footprints (their centres `width` / 2 plus
    half a finger's thickness either side along the angle, each finger's length across
    it). A footprint off the grid is no room (the bin wall)."""
    length, thickness = FINGER_SIZE[0], FINGER_SIZE[1]
    k = max(1, int(round(thickness / resolution)) | 1)  # odd
    padded = np.pad(height, k // 2, mode="constant", constant_values=np.inf)
    square = np.lib.stride_tricks.sliding_window_view(padded, (k, k)).max(axis=(2, 3))
    reach = (width / 2.0 + thickness / 2.0) / resolution
    # squares no farther apart than their side, so the footprint has no gaps
    along = np.linspace(-length / 2.0, length / 2.0, 1 + int(np.ceil(length / (k * resolution)))) / resolution
    rows, cols = height.shape
    out = np.zeros((N_ANGLES, rows, cols), bool)
    for r in range(N_ANGLES):
        a = r * np.pi / N_ANGLES
        finger = np.full((rows, cols), -np.inf)  # the highest point under a finger centred on each cell
        for t in along:  # squares along the finger's length, across the closing direction
            finger = np.maximum(finger, _shifted(square, int(round(t * np.cos(a))), int(round(-t * np.sin(a)))))
        room = np.full((rows, cols), np.inf)
        for sign in (1, -1):  # +x = +col, +y = +row
            room = np.minimum(room, height - _shifted(finger, int(round(sign * reach * np.sin(a))),
                                                      int(round(sign * reach * np.cos(a)))))
        out[r] = on_object & (room >= MIN_HILL)
    return out


def _shifted(a: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """b[i, j] = a[i + dr, j + dc], infinity where that is off the grid."""
    rows, cols = a.shape
    out = np.full_like(a, np.inf, dtype=float)
    r0, r1 = max(0, -dr), min(rows, rows - dr)
    c0, c1 = max(0, -dc), min(cols, cols - dc)
    if r0 < r1 and c0 < c1:
        out[r0:r1, c0:c1] = a[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
    return out


def sample_candidates(mask: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) cells (col, row) and (k,) angle indices, k <= n: (cell, angle) pairs of
    `candidate_mask`, uniformly without replacement."""
    angles, rows, cols = np.nonzero(mask)
    pick = rng.choice(angles.size, size=min(int(n), angles.size), replace=False) if angles.size else np.zeros(0, int)
    return np.stack([cols[pick], rows[pick]], axis=1), angles[pick]


def run_grasp_trials(scene: Scene, n: int, width: float, rng: np.random.Generator,
                     candidates: int = 0) -> list[GraspTrial]:
    """`n` uniform grasp trials (fewer if fewer cells show an object), then `candidates`
    trials where `candidate_mask` leaves the fingers room, on the scene's heightmap grid."""
    p.restoreState(scene.state, physicsClientId=scene.world.client)  # the settled scene, not the last try's
    height, body_map = ground_truth_heightmap(scene.world.client, scene.grid)
    bodies = scene.object_bodies()
    cells, angle_idx = sample_cells(body_map, bodies, n, rng)
    plan = [(c, r, "uniform") for c, r in zip(cells, angle_idx)]
    if candidates:
        on_object = np.isin(body_map, list(bodies))
        cells, angle_idx = sample_candidates(candidate_mask(height, on_object, width, scene.grid.resolution),
                                             candidates, rng)
        plan += [(c, r, "candidate") for c, r in zip(cells, angle_idx)]
    reach = int(np.ceil(REACH / scene.grid.resolution))
    rows, cols = height.shape
    trials = []
    for (col, row), r, sampler in plan:
        x, y = scene.grid.cell_xy(int(row), int(col))
        angle = float(r) * np.pi / N_ANGLES
        near = height[max(0, row - reach):min(rows, row + reach + 1), max(0, col - reach):min(cols, col + reach + 1)]
        clear_z = scene.grid.z[0] + float(near.max()) + CLEARANCE
        good, reason, body = try_grasp(scene, x, y, angle, width, float(height[row, col]), clear_z)
        trials.append(GraspTrial((int(col), int(row)), angle, float(width), good, reason, body, sampler))
    return trials
