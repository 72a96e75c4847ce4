"""Build one data-set scene: the empty bin's views, the objects dropped, the views again.

The backgrounds are rendered in a world of the same cell with nothing in the bin
(the ARC data captured the empty bin before the objects went in). Each view also gets
a segmentation image (which body every pixel shows), used only to sample trial pixels
on objects and to keep a painted suction label on its own object; it is not a
prediction input. Ground truth along rays (`cast`, `ground_truth_heightmap`) meets the
objects' collision shapes, which is what the tools meet.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.datagen.config import BIN, Grid, SceneJob, heightmap_grid, layout
from sim.layout import CameraSpec, overhead_cameras
from sim.objects import ObjectSpec, pool_object_set
from sim.pb import p
from sim.render import cam_to_world, intrinsics_matrix, projection_matrix, view_matrix
from sim.world import SimWorld

#: Rays per pybullet batch call (pybullet caps a batch).
RAY_BATCH = 8192


@dataclass
class Capture:
    """One overhead camera's images of the scene and of the empty bin."""

    camera: str  # the sim camera's name, "tote-0"
    spec: CameraSpec
    color: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres, 0 = nothing
    background_color: np.ndarray
    background_depth: np.ndarray
    segmentation: np.ndarray  # (H, W) int32 body unique id per pixel, -1 = none

    @property
    def K(self) -> np.ndarray:
        return intrinsics_matrix(self.spec)

    @property
    def cam_to_world(self) -> np.ndarray:
        return cam_to_world(self.spec)


@dataclass
class Scene:
    job: SceneJob
    world: SimWorld
    objects: list[ObjectSpec]
    captures: list[Capture]
    grid: Grid
    state: int  # pybullet saveState id of the settled scene: every trial starts from it

    def object_bodies(self) -> set[int]:
        return {o.body for o in self.world.objects.values()}

    def close(self) -> None:
        self.world.close()


def camera_names() -> list[str]:
    """The bin's overhead cameras, as SimWorld names them."""
    return [c.name for c in overhead_cameras(BIN)]


def render_segmentation(client: int, spec: CameraSpec) -> np.ndarray:
    """(H, W) int32: the unique id of the body each pixel shows (-1 for none), same matrices as sim.render."""
    _, _, _, _, seg = p.getCameraImage(spec.width, spec.height, view_matrix(spec), projection_matrix(spec),
                                       renderer=p.ER_TINY_RENDERER, shadow=0, physicsClientId=client)
    seg = np.asarray(seg, dtype=np.int64).reshape(spec.height, spec.width)
    return np.where(seg < 0, -1, seg & ((1 << 24) - 1)).astype(np.int32)


_EMPTY_BIN: dict[tuple[int, int], dict[str, tuple[np.ndarray, np.ndarray]]] = {}


def empty_bin_views(resolution: tuple[int, int], depth_noise: float, seed: int,
                    camera_noise: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{camera: (colour, depth)} of the bin with nothing in it. Without noise the empty bin
    looks the same in every scene: rendered once per process."""
    exact = depth_noise == 0 and not camera_noise
    if exact and resolution in _EMPTY_BIN:
        return _EMPTY_BIN[resolution]
    empty = SimWorld(layout(), [], seed=seed, source=BIN.name, depth_noise=depth_noise, settle_steps=1,
                     camera_resolution=resolution, camera_noise=camera_noise)
    try:
        views = {name: empty.render(name) for name in camera_names()}
    finally:
        empty.close()
    if exact:
        _EMPTY_BIN[resolution] = views
    return views


def scene_objects(job: SceneJob) -> list[ObjectSpec]:
    """The objects of a scene. Blobs: `objects` from the split's random_urdfs pool. ARC:
    a test scene holds novel ARC items only; a train scene half known ARC items, half
    blobs of the known pool (no novel item is ever in a train scene)."""
    cfg = job.config
    blobs = dict(porous_fraction=cfg.porous_fraction, scale_range=tuple(cfg.scale_range))
    if cfg.object_set == "blobs":
        return pool_object_set(job.seed, cfg.objects, job.pool, **blobs)
    from sim.arc_items import arc_object_set, read_items

    items = read_items()
    if job.pool == "novel":
        return arc_object_set(items, job.seed, cfg.objects, known_share=0.0)
    n_arc = cfg.objects // 2 + cfg.objects % 2
    return (arc_object_set(items, job.seed, n_arc, known_share=1.0)
            + pool_object_set(job.seed, cfg.objects - n_arc, job.pool, **blobs))


def build_scene(job: SceneJob) -> Scene:
    """The settled scene of `job`, rendered, with its state saved; close() it when done."""
    cfg = job.config
    specs = scene_objects(job)
    resolution = (cfg.camera_width, cfg.camera_height)
    backgrounds = empty_bin_views(resolution, cfg.depth_noise, job.seed, cfg.camera_noise)
    world = SimWorld(layout(), specs, seed=job.seed, source=BIN.name, depth_noise=cfg.depth_noise,
                     camera_resolution=resolution, camera_noise=cfg.camera_noise)
    try:
        captures = []
        for name in camera_names():
            spec = world.cameras[name]
            color, depth = world.render(name)
            bg_color, bg_depth = backgrounds[name]
            captures.append(Capture(name, spec, color, depth, bg_color, bg_depth,
                                    render_segmentation(world.client, spec)))
        state = p.saveState(physicsClientId=world.client)
    except BaseException:
        world.close()
        raise
    return Scene(job, world, specs, captures, heightmap_grid(cfg.resolution), state)


def cast(client: int, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each ray: body id (-1 = none), world point, unit normal (NaN where no hit)."""
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    ends = np.asarray(ends, dtype=float).reshape(-1, 3)
    bodies = np.full(len(starts), -1, dtype=np.int32)
    points = np.full((len(starts), 3), np.nan)
    normals = np.full((len(starts), 3), np.nan)
    for i in range(0, len(starts), RAY_BATCH):
        hits = p.rayTestBatch(starts[i:i + RAY_BATCH].tolist(), ends[i:i + RAY_BATCH].tolist(), numThreads=1,
                              physicsClientId=client)
        for k, h in enumerate(hits):
            if h[0] >= 0:
                bodies[i + k] = h[0]
                points[i + k] = h[3]
                normals[i + k] = h[4]
    return bodies, points, normals


def pixel_rays(spec: CameraSpec, pixels: np.ndarray, length: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """World start (the camera centre) and end points of the rays through pixels (u, v)."""
    pix = np.asarray(pixels, dtype=float).reshape(-1, 2)
    K, T = intrinsics_matrix(spec), cam_to_world(spec)
    d = np.stack([(pix[:, 0] - K[0, 2]) / K[0, 0], (pix[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(pix))], axis=1)
    d = d @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    start = np.repeat(T[:3, 3][None], len(pix), axis=0)
    return start, start + length * d


def ground_truth_heightmap(client: int, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Height above the floor (float32) and the body hit, per grid cell, by rays straight down."""
    rows, cols = grid.shape
    cc, rr = np.meshgrid(np.arange(cols), np.arange(rows))
    x = grid.x[0] + (cc.ravel() + 0.5) * grid.resolution
    y = grid.y[0] + (rr.ravel() + 0.5) * grid.resolution
    starts = np.stack([x, y, np.full(x.size, grid.z[1])], axis=1)
    ends = np.stack([x, y, np.full(x.size, grid.z[0] - 0.01)], axis=1)
    bodies, points, _ = cast(client, starts, ends)
    height = np.where(bodies >= 0, np.nan_to_num(points[:, 2], nan=grid.z[0]) - grid.z[0], 0.0)
    return np.clip(height, 0.0, None).astype(np.float32).reshape(rows, cols), bodies.reshape(rows, cols)
