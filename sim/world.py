"""The deterministic pybullet work-cell.

Built from a seed: the same layout, object set and seed give the same scene, step for
step (DIRECT mode, fixed time step, deterministic overlapping pairs). Bounds are in
step counts, never wall-clock time. To start over, build a new world from the seed
rather than restoring state.
"""
from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import numpy as np
from sim.pb import p, run_to_end

from sim.effector import Effector
from sim.hinged import body_aabb, links, set_hinge_friction
from sim.jaws import JawGripper
from sim.layout import BinSpec, CameraSpec, CellLayout, overhead_cameras
from sim.objects import ObjectSpec
from sim.render import render
from sim.sensors import rgbd_sensor
from sim.suction_model import SealTag

log = logging.getLogger(__name__)

TIME_STEP = 1.0 / 240.0
#: Where the tool not in use waits: far beside the cell, out of every camera's view.
PARK_POSITION = (3.0, 0.0, 0.6)
#: Simulated seconds a tool change takes (the real cell flips its suction cup or swaps tools).
TOOL_CHANGE_S = 1.0
TOOLS = ("suction", "gripper")
#: A bin's floor slab, metres below its inner floor: thick, so that fingers pressing a thin
#: product down cannot push it through (a 1 cm slab let glue sticks tunnel out of the tote).
BIN_FLOOR_THICKNESS = 0.04
#: Contact stiffness of every object, N/m (critically damped for its mass): a product gives
#: as packaging and finger pads do, a millimetre under the fingers' 100 N. With pybullet's
#: default rigid contacts (ERP 0.2) the solver could not hold an object squeezed between
#: the closing fingers and the floor: light thin products (flashlight, band-aid box) sank 1
#: to 2 cm into the slab, where neither the cameras nor the fingers reach them.
OBJECT_CONTACT_STIFFNESS = 1e5
#: Times a product that bounced out of its bin while the scene was built is dropped again.
DROP_RETRIES = 3
#: A built scene of products is stepped until nothing moves faster than this (m/s), for at
#: most REST_MOST_S simulated seconds (`SimWorld._settle_to_rest`).
REST_SPEED = 0.005
REST_MOST_S = 10.0
#: (roll, pitch) that put each of a box's six faces down.
_LYING_FACES = ((0.0, 0.0), (np.pi, 0.0), (np.pi / 2, 0.0), (-np.pi / 2, 0.0), (0.0, np.pi / 2), (0.0, -np.pi / 2))


def _products(specs: list[ObjectSpec]) -> bool:
    """Textured products (the ARC items) are dropped lying, one by one, and dropped again
    when they end outside their bin; blobs are scattered and left where they settle."""
    return any(s.texture is not None for s in specs)


def apply_look(client: int, body: int, spec: ObjectSpec, textures: dict[str, int]) -> None:
    """Show the object as it looks: its texture (ARC items) or its flat colour (blobs).

    `textures` caches loaded images by path, so each is loaded once per client."""
    if spec.texture is None:
        for link in links(client, body):
            p.changeVisualShape(body, link, rgbaColor=[*spec.color, 1.0], physicsClientId=client)
        return
    if spec.texture not in textures:
        textures[spec.texture] = p.loadTexture(spec.texture, physicsClientId=client)
    for link in links(client, body):
        p.changeVisualShape(body, link, textureUniqueId=textures[spec.texture], rgbaColor=[1, 1, 1, 1],
                            physicsClientId=client)


@dataclass
class SimObject:
    spec: ObjectSpec
    body: int


class SimWorld:
    def __init__(self, layout: CellLayout, objects: list[ObjectSpec], seed: int = 0,
                 source: str = "tote", depth_noise: float = 0.0, settle_steps: int = 480,
                 camera_resolution: tuple[int, int] = (640, 480), fill: dict[str, int] | None = None,
                 camera_noise: bool = False) -> None:
        self.layout = layout
        self.seed = seed
        # pybullet is not thread-safe: device emulators serving this world from their own
        # threads, and the sim HAL devices, take this lock around every call into it.
        self.lock = threading.RLock()
        self.rng = np.random.default_rng(seed)
        self.camera_noise = camera_noise  # SR300-like depth holes and noise, colour noise
        self.sensor_rng = np.random.default_rng([seed, 11])  # the cameras' own, so noise leaves the scene alone
        self.client = p.connect(p.DIRECT)
        p.resetSimulation(physicsClientId=self.client)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setTimeStep(TIME_STEP, physicsClientId=self.client)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=self.client)
        self.steps = 0
        self.static_bodies: list[int] = []
        self.bin_bodies: dict[str, list[int]] = {}  # each bin's floor and walls
        self._build_floor()
        for spec in layout.bins:
            self._build_bin(spec)
        self.cameras: dict[str, CameraSpec] = {}
        w, h = camera_resolution
        for spec in layout.bins:
            for cam in overhead_cameras(spec, width=w, height_px=h):
                self.cameras[cam.name] = CameraSpec(**{**cam.__dict__, "depth_noise": depth_noise})
        for cam in layout.station.cameras():
            self.cameras[cam.name] = cam
        self.effector = Effector(self.client, TIME_STEP, start=layout.home)
        self.jaws = JawGripper(self.client, TIME_STEP, start=PARK_POSITION)
        self.tool = "suction"  # which tool the arm moves: the suction effector or the jaws
        self.last_held: int | None = None  # the body most recently picked by either tool
        self.objects: dict[str, SimObject] = {}
        self._textures: dict[str, int] = {}  # image path -> pybullet texture id
        # `fill` drops the objects, in order, that many into each named bin; else all into `source`
        start = 0
        groups = []
        for bin_name, count in (fill or {source: len(objects)}).items():
            specs, bin_spec = objects[start:start + count], layout.bin(bin_name)
            self._spawn(specs, bin_spec, 0)
            groups.append((specs, bin_spec))
            start += count
        if start != len(objects):
            raise ValueError(f"fill places {start} objects but {len(objects)} were given")
        self.step(settle_steps)
        self._drop_again_what_left(groups)  # a product left perched on the pile may slide out while it settles
        if settle_steps and any(_products(specs) for specs, _ in groups):
            self._settle_to_rest(groups)
        #: What the product catalog lists (the sim backend sets the whole item set here).
        self.catalog: list[ObjectSpec] = list(objects)

    # -- construction ---------------------------------------------------------------
    def _build_floor(self) -> None:
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=[2, 2, 0.01], physicsClientId=self.client)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=[2, 2, 0.01], rgbaColor=[0.8, 0.78, 0.72, 1],
                                  physicsClientId=self.client)
        body = p.createMultiBody(0, col, vis, basePosition=[0, 0, -0.03], physicsClientId=self.client)
        self.static_bodies.append(body)

    def _build_bin(self, spec: BinSpec) -> None:
        cx, cy, cz = spec.center
        sx, sy = spec.size
        t, hgt = spec.wall_thickness, spec.wall_height
        f = BIN_FLOOR_THICKNESS
        boxes = [  # (half extents, centre offset): floor, four walls
            ((sx / 2 + t, sy / 2 + t, f / 2), (0, 0, -f / 2)),
            ((t / 2, sy / 2 + t, hgt / 2), (-(sx / 2 + t / 2), 0, hgt / 2)),
            ((t / 2, sy / 2 + t, hgt / 2), (sx / 2 + t / 2, 0, hgt / 2)),
            ((sx / 2, t / 2, hgt / 2), (0, -(sy / 2 + t / 2), hgt / 2)),
            ((sx / 2, t / 2, hgt / 2), (0, sy / 2 + t / 2, hgt / 2)),
        ]
        for half, off in boxes:
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(spec.color),
                                      physicsClientId=self.client)
            body = p.createMultiBody(0, col, vis, basePosition=[cx + off[0], cy + off[1], cz + off[2]],
                                     physicsClientId=self.client)
            self.static_bodies.append(body)
            self.bin_bodies.setdefault(spec.name, []).append(body)

    def _spawn(self, specs: list[ObjectSpec], bin_spec: BinSpec, settle_steps: int) -> None:
        if _products(specs):
            self._drop_lying(specs, bin_spec)
            return
        cx, cy, cz = bin_spec.center
        sx, sy = bin_spec.size
        margin = 0.07
        for i, spec in enumerate(specs):
            x = cx + self.rng.uniform(-sx / 2 + margin, sx / 2 - margin)
            y = cy + self.rng.uniform(-sy / 2 + margin, sy / 2 - margin)
            z = cz + 0.08 + 0.06 * i
            orn = p.getQuaternionFromEuler(self.rng.uniform(0, 2 * np.pi, 3).tolist())
            self.add_object(spec, (x, y, z), orn, settle_steps=60)
        if settle_steps:
            self.step(settle_steps)

    def _drop_lying(self, specs: list[ObjectSpec], bin_spec: BinSpec) -> None:
        """Drop products one by one onto the pile, lying on a face at a random turn, as a
        person empties a bag into a tote; one that bounced out is dropped again nearer the
        middle (up to `DROP_RETRIES` times), so the scene holds what it was given."""
        cx, cy, cz = bin_spec.center
        sx, sy = bin_spec.size
        for spec in specs:
            x = cx + self.rng.uniform(-sx / 2 + 0.08, sx / 2 - 0.08)
            y = cy + self.rng.uniform(-sy / 2 + 0.08, sy / 2 - 0.08)
            face = self.rng.integers(0, 6)
            roll, pitch = _LYING_FACES[int(face)]
            yaw = self.rng.uniform(0, 2 * np.pi)
            orn = p.getQuaternionFromEuler([roll + self.rng.normal(0, 0.1), pitch + self.rng.normal(0, 0.1), yaw])
            self.add_object(spec, (x, y, self._pile_top(bin_spec) + 0.15), orn, settle_steps=0)
            body = self.body_of(spec.name)
            lo, hi = body_aabb(self.client, body)
            if hi[1] - lo[1] > 0.6 * sy:  # too long for the bin's width: turned to lie along its length
                orn = self._turned_to_fit(body, orn)
                p.resetBasePositionAndOrientation(body, (x, y, self._pile_top(bin_spec) + 0.15), orn,
                                                  physicsClientId=self.client)
            self.step(90)
        self._drop_again_what_is_outside(specs, bin_spec)

    def _drop_again_what_left(self, groups) -> bool:
        """`_drop_again_what_is_outside` for each group of products and its bin; True when
        any had left."""
        dropped = False
        for specs, bin_spec in groups:
            if _products(specs):
                dropped |= self._drop_again_what_is_outside(specs, bin_spec)
        return dropped

    def _drop_again_what_is_outside(self, specs: list[ObjectSpec], bin_spec: BinSpec) -> bool:
        """Drop each of `specs` that is not in the bin again nearer its middle, up to
        `DROP_RETRIES` times; one still outside then is laid into the lowest part of the
        bin (`_lay_low`): dropped onto the top of a tall pile three times, the mesh cup of
        fault-mix seed 25454 stayed on the tote's wall, and that run began with 19 objects.
        True when any was outside."""
        cx, cy, cz = bin_spec.center
        sx, sy = bin_spec.size
        moved = False
        for _ in range(DROP_RETRIES):
            outside = self._outside(specs, bin_spec)
            if not outside:
                return moved
            for name in outside:
                body = self.body_of(name)
                orn = self._turned_to_fit(body, p.getQuaternionFromEuler([0.0, 0.0, 0.0]))
                x = cx + self.rng.uniform(-sx / 6, sx / 6)
                y = cy + self.rng.uniform(-sy / 6, sy / 6)
                self.set_pose(name, (x, y, self._pile_top(bin_spec) + 0.1), orn, settle_steps=150)
            moved = True
        left = self._outside(specs, bin_spec)
        for name in left:
            self._lay_low(name, bin_spec)
        return moved or bool(left)

    def _settle_to_rest(self, groups, speed: float = REST_SPEED, chunk: int = 120, most_s: float = REST_MOST_S) -> None:
        """Step until no object moves faster than `speed` (m/s), for at most `most_s`
        simulated seconds, dropping again a product that left its bin meanwhile: a scene
        starts at rest, with everything where the task says. Stow seed 101: the bath sponge,
        perched on the pile when the scene was handed over, slid into bin-b in the run's
        first seconds, before the tree had weighed anything, so no scale could tell."""
        for _ in range(max(1, int(most_s / (chunk * TIME_STEP)))):
            self.step(chunk)
            if not self._drop_again_what_left(groups) and self._fastest() < speed:
                return

    def _fastest(self) -> float:
        """The largest linear speed of any object's base (m/s)."""
        return max((float(np.linalg.norm(p.getBaseVelocity(o.body, physicsClientId=self.client)[0]))
                    for o in self.objects.values()), default=0.0)

    def _outside(self, specs: list[ObjectSpec], bin_spec: BinSpec) -> list[str]:
        inside = set(self.contents(bin_spec.name))
        return [n for n, o in self.objects.items() if o.spec in specs and n not in inside]

    def _lay_low(self, name: str, bin_spec: BinSpec, grid: tuple[int, int] = (24, 16)) -> None:
        """Lay `name` lying flat, narrowest across the bin, 1 cm above the lowest part of the
        bin's surface that its footprint fits in (rays straight down on a grid), and let it
        settle there."""
        body = self.body_of(name)
        orn = self._turned_to_fit(body, p.getQuaternionFromEuler([0.0, 0.0, 0.0]))
        p.resetBasePositionAndOrientation(body, (0.0, 0.0, 5.0), orn, physicsClientId=self.client)
        lo, hi = body_aabb(self.client, body)
        pos = np.asarray(p.getBasePositionAndOrientation(body, physicsClientId=self.client)[0])
        half = (hi[:2] - lo[:2]) / 2.0
        cx, cy, cz = bin_spec.center
        sx, sy = bin_spec.size
        span_x, span_y = max(sx / 2 - half[0] - 0.01, 0.0), max(sy / 2 - half[1] - 0.01, 0.0)
        xs = np.linspace(cx - span_x, cx + span_x, grid[0])
        ys = np.linspace(cy - span_y, cy + span_y, grid[1])
        top = cz + bin_spec.wall_height + 1.0
        offsets = [(dx, dy) for dx in (-half[0], 0.0, half[0]) for dy in (-half[1], 0.0, half[1])]
        cells = [(x, y) for x in xs for y in ys]
        starts = [(x + dx, y + dy, top) for x, y in cells for dx, dy in offsets]
        ends = [(x + dx, y + dy, cz - 0.05) for x, y in cells for dx, dy in offsets]
        hits = p.rayTestBatch(starts, ends, physicsClientId=self.client)  # one batch for the whole grid
        fractions = np.array([h[2] for h in hits]).reshape(len(cells), len(offsets))
        heights = top - (top - cz + 0.05) * fractions.min(axis=1)  # the highest point under each footprint
        best, best_z = (cx, cy), np.inf
        for (x, y), z in zip(cells, heights):
            if z < best_z - 1e-6:
                best, best_z = (float(x), float(y)), float(z)
        centre = (best[0], best[1], best_z + (pos[2] - lo[2]) + 0.01)
        self.set_pose(name, centre, orn, settle_steps=150)

    def _turned_to_fit(self, body: int, orientation) -> tuple[float, ...]:
        """`orientation` turned about the vertical so the body's footprint is narrowest in y
        (bins are longer in x), in 15 degree steps."""
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        best, best_width = tuple(orientation), np.inf
        for yaw in np.arange(0.0, np.pi, np.pi / 12):
            turn = p.getQuaternionFromEuler([0.0, 0.0, float(yaw)])
            orn = p.multiplyTransforms([0, 0, 0], turn, [0, 0, 0], orientation)[1]
            p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=self.client)
            lo, hi = body_aabb(self.client, body)
            if hi[1] - lo[1] < best_width - 1e-4:
                best, best_width = tuple(orn), hi[1] - lo[1]
        return best

    def _pile_top(self, bin_spec: BinSpec) -> float:
        """Height of the highest object over a bin (its floor when empty)."""
        top = bin_spec.center[2]
        for name, obj in self.objects.items():
            if bin_spec.contains(self.position(name)):
                top = max(top, body_aabb(self.client, obj.body)[1][2])
        return top

    def add_object(self, spec: ObjectSpec, position, orientation=(0.0, 0.0, 0.0, 1.0), settle_steps: int = 120) -> None:
        """Put one more object into the scene (scripted scenes, tests) and let it settle."""
        if spec.name in self.objects:
            raise ValueError(f"the scene already has an object named {spec.name!r}")
        body = p.loadURDF(spec.urdf, list(position), list(orientation), globalScaling=spec.scale,
                          physicsClientId=self.client)
        parts = links(self.client, body)  # one, or a hinged item's pieces (sim.hinged)
        shares = [p.getDynamicsInfo(body, link, physicsClientId=self.client)[0] for link in parts]
        total = sum(shares)
        for link, share in zip(parts, shares):
            mass = spec.mass * share / total if len(parts) > 1 else spec.mass
            p.changeDynamics(body, link, mass=mass, lateralFriction=spec.friction,
                             contactStiffness=OBJECT_CONTACT_STIFFNESS,
                             contactDamping=2.0 * np.sqrt(OBJECT_CONTACT_STIFFNESS * mass), physicsClientId=self.client)
        set_hinge_friction(self.client, body)
        apply_look(self.client, body, spec, self._textures)
        self.objects[spec.name] = SimObject(spec, body)
        self.step(settle_steps)

    def set_pose(self, name: str, position, orientation=(0.0, 0.0, 0.0, 1.0), settle_steps: int = 120) -> None:
        """Teleport an object (scripted scenes, tests) and let it settle."""
        body = self.body_of(name)
        p.resetBasePositionAndOrientation(body, list(position), list(orientation), physicsClientId=self.client)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        self.step(settle_steps)

    # -- time -----------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """`n` physics steps with the tools where they are; what the cup holds stays on it
        (it is carried rigidly, so it is put back on the cup after each step)."""
        holding = self.effector.held is not None
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)
            if holding:
                self.effector.hold_still()
        self.steps += n

    @property
    def time(self) -> float:
        """Simulated seconds since the world was built (effector moves included)."""
        return (self.steps + self.effector.steps + self.jaws.steps) * TIME_STEP

    # -- tools ----------------------------------------------------------------------
    def tool_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and orientation (x, y, z, w) of the active tool's centre point."""
        t = self.effector if self.tool == "suction" else self.jaws
        return t.position.copy(), t.orientation.copy()

    def set_tool(self, name: str) -> None:
        """Change tools: the new one takes the old one's pose, the old one is parked.

        Only an empty tool is changed (what a tool holds stays with it). Takes
        `TOOL_CHANGE_S` of simulated time.
        """
        run_to_end(self.set_tool_steps(name))

    def set_tool_steps(self, name: str):
        """`set_tool` as a step routine (RuntimeError at once while the tool holds something)."""
        if name not in TOOLS:
            raise KeyError(f"no tool {name!r}; tools are {list(TOOLS)}")
        if name == self.tool:
            return
        if self.held_bodies():
            raise RuntimeError(f"cannot change to {name!r} while the {self.tool} holds an object")
        pos, orn = self.tool_pose()
        park = np.asarray(PARK_POSITION, dtype=float)
        if name == "gripper":
            self.effector.release()
            self.effector.teleport(park, orn)
            self.jaws.teleport(pos, orn)
        else:
            self.jaws.teleport(park, orn)
            self.effector.teleport(pos, orn)
        self.tool = name
        yield from self.step_routine(int(round(TOOL_CHANGE_S / TIME_STEP)))

    def move_tool(self, position, orientation, speed: float, guarded: bool) -> tuple[bool, np.ndarray, np.ndarray, float]:
        """Move the active tool in a straight line; -> (hit, position, orientation, travelled)."""
        return run_to_end(self.move_tool_steps(position, orientation, speed, guarded))

    def move_tool_steps(self, position, orientation, speed: float, guarded: bool, accel: float | None = None):
        """`move_tool` as a step routine (yields each physics step's seconds); closed
        early, the tool stops where it is. `accel`: the acceleration limit (m/s^2), if any."""
        if self.tool == "suction":
            out = yield from self.effector.move_steps(position, orientation, speed, guarded, self.obstacles(),
                                                      accel=accel)
            return out.hit, out.position, out.orientation, out.travelled
        hit, travelled = yield from self.jaws.move_steps(position, orientation, speed, guarded,
                                                         carried=frozenset(self.jaws_held()), accel=accel)
        return hit, self.jaws.position.copy(), self.jaws.orientation.copy(), travelled

    def step_routine(self, n: int):
        """`step(n)` as a step routine."""
        for _ in range(n):
            self.step(1)
            yield TIME_STEP

    def jaws_held(self) -> list[int]:
        """Objects the jaws hold: closed on something, the objects touching a finger, and
        those touching them (two objects squeezed together are both held)."""
        if not self.jaws.closing or self.jaws.width() <= self.jaws.closed_below:
            return []
        bodies = {o.body for o in self.objects.values()}
        touching = set()
        for link in (0, 1):
            for c in p.getContactPoints(bodyA=self.jaws.body, linkIndexA=link, physicsClientId=self.client):
                if c[2] in bodies:
                    touching.add(c[2])
        held = set(touching)
        for body in touching:
            for c in p.getContactPoints(bodyA=body, physicsClientId=self.client):
                if c[2] in bodies:
                    held.add(c[2])
        return sorted(held)

    def held_bodies(self) -> list[int]:
        held = [self.effector.held] if self.effector.held is not None else []
        return held + [b for b in self.jaws_held() if b not in held]

    # -- queries --------------------------------------------------------------------
    def body_of(self, name: str) -> int:
        return self.objects[name].body

    def name_of(self, body: int) -> str | None:
        for name, obj in self.objects.items():
            if obj.body == body:
                return name
        return None

    def masses(self) -> dict[int, float]:
        return {o.body: o.spec.mass for o in self.objects.values()}

    def porous(self) -> dict[int, bool]:
        return {o.body: o.spec.porous for o in self.objects.values()}

    def seal_tags(self) -> dict[int, SealTag]:
        """The porous objects' sealable tags, in their bodies' frames (at the spec's scale)."""
        return {o.body: o.spec.seal_tag.scaled(o.spec.scale) for o in self.objects.values()
                if o.spec.seal_tag is not None}

    def obstacles(self) -> list[int]:
        return self.static_bodies + [o.body for o in self.objects.values()]

    def position(self, name: str) -> np.ndarray:
        return np.asarray(p.getBasePositionAndOrientation(self.body_of(name), physicsClientId=self.client)[0])

    def contents(self, bin_name: str) -> list[str]:
        """Objects resting in a bin now: inside its walls and borne by it, on its floor or walls
        or on objects that are (what a scale under it weighs). The held object, and one
        hanging from the opened jaws above the bin, are in no bin."""
        spec = self.layout.bin(bin_name)
        held = set(self.held_bodies())
        inside = {o.body: n for n, o in self.objects.items() if o.body not in held and spec.contains(self.position(n))}
        resting: set[int] = set()
        frontier = set(self.bin_bodies.get(bin_name, ()))
        while frontier:  # outwards from the bin through touching objects
            reached = set()
            for body in frontier:
                for c in p.getContactPoints(bodyA=body, physicsClientId=self.client):
                    if c[2] in inside and c[2] not in resting:
                        resting.add(c[2])
                        reached.add(c[2])
            frontier = reached
        return sorted(inside[b] for b in resting)

    def tool_touches(self, bin_name: str, contents: list[str] | None = None) -> bool:
        """Whether a tool (the cup, its rod or the jaws) presses on the bin or on what rests
        in it (a scale under the bin feels it); what the tool holds does not count.
        `contents`: the bin's `contents()`, when the caller has them already."""
        resting = {self.objects[n].body for n in (self.contents(bin_name) if contents is None else contents)}
        targets = resting | set(self.bin_bodies.get(bin_name, ()))
        for tool in (self.effector.body, self.effector.rod, self.jaws.body):
            for c in p.getContactPoints(bodyA=tool, physicsClientId=self.client):
                if c[2] in targets:
                    return True
        return False

    def held_object(self) -> str | None:
        held = self.held_bodies()
        return self.name_of(held[0]) if held else None

    def activate_suction(self):
        """Vacuum on at the suction effector; -> the seal model's verdict."""
        seal = self.effector.activate_suction(self.masses(), self.porous(), self.seal_tags())
        self.note_picked()
        return seal

    def note_picked(self) -> None:
        """Remember what a tool holds now as the last picked object (ground truth for scoring)."""
        held = self.held_bodies()
        if held:
            self.last_held = held[0]

    def bin_mass(self, bin_name: str, contents: list[str] | None = None) -> tuple[float, bool]:
        """Total mass (kg) resting in a bin, and whether its load is still: everything in it
        at rest, and nothing inside its walls, below their top, in the air (an object that
        bounced as it was let go, or is falling in: the load cell is about to feel it land,
        though no contact carries its weight at this instant; what rides on the tool's load
        above the walls is not landing). `contents`: the bin's `contents()`, when the
        caller has them already."""
        contents = self.contents(bin_name) if contents is None else contents
        total, still = 0.0, True
        for name in contents:
            obj = self.objects[name]
            total += obj.spec.mass
            lin, _ = p.getBaseVelocity(obj.body, physicsClientId=self.client)
            still = still and float(np.linalg.norm(lin)) < 0.01
        if still:
            spec, held, resting = self.layout.bin(bin_name), set(self.held_bodies()), set(contents)
            rim = spec.center[2] + spec.wall_height  # above it: carried on the tool, not landing
            still = not any(o.body not in held and n not in resting and spec.contains(pos) and pos[2] <= rim
                            for n, o in self.objects.items() for pos in (self.position(n),))
        return total, still

    def render(self, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """What the camera reports: the rendered frame through the SR300-like sensor model
        (`sim.sensors.rgbd_sensor`) when the world has `camera_noise`."""
        if not self.camera_noise:
            return render(self.client, self.cameras[camera], self.rng)
        seg: list = []
        color, depth = render(self.client, self.cameras[camera], self.rng, segmentation=seg)
        see_through = [o.body for o in self.objects.values() if o.spec.transparent]
        transparent = np.isin(seg[0], see_through) if see_through else None
        return rgbd_sensor(color, depth, transparent, self.sensor_rng)

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None  # type: ignore[assignment]
