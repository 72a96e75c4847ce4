"""Preprocessed ARC item assets: a decimated textured visual mesh, a convex decomposition
for collisions, and a URDF, cached under the user's cache directory.

What `prepare` does to an item, every step a pure function of its files (so the cache
is rebuilt identically on any machine, and whenever the item's files change):

1. Scanned items: read `mesh/mesh.obj` with its materials (`sim.meshes.read_obj`), scale
   it uniformly so that its largest robust extent (1st to 99th percentile of the
   vertices, which ignores the scan's stray spikes) equals the largest of `info.json`'s
   dimensions, centre it on that robust box, decimate it to `MAX_FACES` faces, and bake
   its material textures into one atlas (pybullet shows one texture per visual shape).
2. Items never scanned: a proxy box, or an upright cylinder for round items
   (`sim.arc_items.CYLINDER_PROXIES`), of the item's dimensions, its product photo on
   every face.
3. Collision shape: pybullet's V-HACD convex decomposition of the scan (packaged goods,
   `CONVEX_TYPES`: the scan itself, which pybullet collides as its convex hull; proxies
   are convex already and collide as their own hull).
4. Winding: pybullet's renderer culls faces seen from behind, and many scans are wound
   inwards, wholly or in patches: from above, the cameras saw through the flashlight's
   or the band-aid box's top to the inside of its bottom, a flat patch at the floor that
   got no grasp. The visual mesh's faces are turned outwards (`sim.meshes.outward`).
5. Flat deformable items (the table cloth, the face cloth, the gloves, the balloons) are
   cut into 2 or 3 pieces on hinges (`sim.hinged`): a piece collides as the convex hull
   of its part of the scan (the points farthest out along `HULL_DIRECTIONS` directions),
   and shows its part of the baked mesh, each in its link's frame (`visual-K.obj`,
   `collision-K.obj`); `visual.obj` holds the whole item, `collision.obj` the whole
   item's V-HACD hulls (the backing, step 6).
6. Holes: the scans miss what the turntable capture never saw (the tissue box's and the
   DVD's sides, the flashlight's ends), and physics has a solid there. Behind the scan
   the visual holds the collision hulls (`sim.hull`), `BACKING_INSET` inwards and in the
   product's colour: a camera looking into a hole sees that solid, not the floor behind
   the item (lying on its side, the tissue box looked like a hollow ring and drew grasps
   on its "walls" that landed on its side).

The cache lives in `$PICKFIRST_CACHE`, else `$XDG_CACHE_HOME/pickfirst`, else
`~/.cache/pickfirst`, in a folder named by `PREP_VERSION` and a hash of the item's
files; it is written to a temporary folder and renamed into place, so two processes
preparing the same item at once never see half an asset. `pickfirst sim prepare-items`
prepares every item ahead of time (`make items`; about 30 s on 2 cores).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sim.arc_items import CYLINDER_PROXIES, SEAL_TAGS, ItemError, ItemInfo
from sim.hinged import HingePlan, hinge_plan, link_origin
from sim.hinged import urdf_text as hinged_urdf_text
from sim.hull import HullError, convex_hull, inset
from sim.meshes import (
    MeshError,
    TexturedMesh,
    bake_atlas,
    box_mesh,
    cylinder_mesh,
    decimate,
    dominant_colour,
    read_obj,
    outward,
    slab,
    transformed,
    with_untextured,
    write_obj,
)
from sim.pb import p
from sim.suction_model import SealTag

#: Bump when what `prepare` writes changes: old caches are then ignored.
PREP_VERSION = 9
#: Faces kept of a scanned mesh (the scans have 1,500 to 24,000).
MAX_FACES = 2500
#: Side of each material's tile in the texture atlas, pixels (the scans' frames are 640x480).
ATLAS_TILE = (480, 360)
#: Packaged goods collide as their convex hull: a decomposition of a thin scanned shell
#: (a clamshell, a book) leaves finger-sized slots between its hulls that a real package
#: does not have, and an opened jaw's finger stayed hooked in one. Irregular items
#: (deformable, other: scissors, spoons, a brush) keep V-HACD's decomposition.
CONVEX_TYPES = frozenset({"box", "book", "clamshell", "wrapped", "cylinder"})
#: How far (metres, along its vertex normals) each collision hull sits inside the scan in
#: the visual: where the scan lies within this of the hull, the scan's texture shows.
BACKING_INSET = 0.003
#: A hinged piece collides as the hull of its scan points farthest out along this many directions.
HULL_DIRECTIONS = 200
#: Product photo as a proxy's texture, pixels.
PROXY_TEXTURE = 256
#: V-HACD settings: at most 16 hulls (depth 4) of 32 vertices each keep contacts cheap:
#: with the defaults the scans made 44 hulls on average, and physics was most of a run's time.
VHACD = dict(resolution=50000, maxNumVerticesPerCH=32, concavity=0.02, depth=4, gamma=0.01, minVolumePerCH=0.0001)


@dataclass(frozen=True)
class PreparedItem:
    urdf: str
    visual: str
    collision: str
    texture: str


def cache_root() -> Path:
    env = os.environ.get("PICKFIRST_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pickfirst"


def item_key(item: ItemInfo) -> str:
    """A hash of what the assets are made from: the item's info, photo and mesh files."""
    h = hashlib.sha1(f"v{PREP_VERSION}".encode())
    files = [Path(item.folder) / "info.json", Path(item.photo)]
    if item.mesh:
        mesh_dir = Path(item.mesh).parent
        files += [Path(item.mesh), mesh_dir / "mesh.mtl"]
        files += sorted((mesh_dir / "textures").glob("*")) if (mesh_dir / "textures").is_dir() else []
    for f in files:
        h.update(f.name.encode())
        try:
            h.update(f.read_bytes())
        except OSError:
            h.update(b"<missing>")
    return h.hexdigest()[:16]


def prepare(item: ItemInfo, root: Path | None = None) -> PreparedItem:
    """The item's assets, built on first use and then read from the cache."""
    root = root if root is not None else cache_root()
    folder = root / "arc-items" / f"{item.name}-{item_key(item)}"
    build_once(folder, "item.urdf", lambda tmp: _build(item, tmp))
    return _prepared(folder)


def build_once(folder: Path, marker: str, build) -> Path:
    """`folder`, made by `build(tmp)` into a temporary folder beside it and renamed into
    place, unless it already holds `marker`: two processes building the same assets at
    once never see half of them, and the loser's copy is dropped."""
    if (folder / marker).exists():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
    try:
        build(tmp)
        try:
            os.rename(tmp, folder)
        except OSError:  # another process got there first: its copy is as good
            if not (folder / marker).exists():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _prepared(folder: Path) -> PreparedItem:
    return PreparedItem(str(folder / "item.urdf"), str(folder / "visual.obj"), str(folder / "collision.obj"),
                        str(folder / "texture.png"))


def _build(item: ItemInfo, out: Path) -> None:
    files = _prepared(out)
    plan = None
    if item.mesh:
        scan = _scanned_mesh(item)
        plan = hinge_plan(_robust_extent(scan), item.type)  # flat deformables: never CONVEX_TYPES
        if item.type not in CONVEX_TYPES:
            shell = str(out / "scan.obj")
            write_obj(scan, shell)
            _convex_decomposition(shell, files.collision, str(out / "vhacd.log"))
            hulls = _hull_points(files.collision)
        else:  # one mesh: pybullet collides a moving body with its convex hull
            write_obj(scan, files.collision)
            hulls = [scan.vertices[np.unique(scan.faces)]]
        mesh, texture = _baked(item, _backed(outward(scan), hulls))
    else:
        mesh, texture = _proxy_visual(item)
        write_obj(mesh, files.collision)
    cv2.imwrite(files.texture, cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
    write_obj(mesh, files.visual, "texture.png")
    if plan is not None:
        _write_pieces(item, out, scan, mesh, plan)
    else:
        Path(files.urdf).write_text(urdf_text(item.name, item.weight, "visual.obj",
                                              "collision.obj"))


def _write_pieces(item: ItemInfo, out: Path, scan, mesh, plan: HingePlan) -> None:
    """A flat deformable item's pieces (`sim.hinged`) and their URDF: each piece collides as
    the hull of its part of the scan's outermost points and shows its part of the baked
    `mesh` (backed, as an irregular item's is, by the whole item's V-HACD hulls)."""
    outer = (-np.inf,) + plan.cuts[1:-1] + (np.inf,)  # the end pieces keep what lies beyond the robust box
    visuals, collisions = [], []
    for k, (lo, hi) in enumerate(zip(outer[:-1], outer[1:])):
        shift = -link_origin(plan, k)
        visuals.append(f"visual-{k}.obj")
        collisions.append(f"collision-{k}.obj")
        write_obj(transformed(slab(mesh, plan.axis, lo, hi), 1.0, shift), str(out / visuals[-1]), "texture.png")
        points = _extreme_points(slab(scan, plan.axis, lo, hi).vertices, HULL_DIRECTIONS)
        write_obj(transformed(_point_mesh(points), 1.0, shift), str(out / collisions[-1]))
    Path(_prepared(out).urdf).write_text(hinged_urdf_text(item.name, item.weight, plan, visuals, collisions))


def _extreme_points(points: np.ndarray, directions: int) -> np.ndarray:
    """The points farthest out along `directions` directions spread evenly round a sphere:
    corners of their convex hull, and a hull of them all but as large. pybullet's contact
    tests visit every vertex of a hull, so few keep them cheap (a piece of the table
    cloth: 2,300 scan points to 20-27)."""
    k = np.arange(directions) + 0.5
    polar, turn = np.arccos(1 - 2 * k / directions), np.pi * (1 + 5 ** 0.5) * k
    dirs = np.stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)], axis=1)
    pts = np.asarray(points, dtype=np.float64)
    return pts[np.unique(np.argmax(pts @ dirs.T, axis=0))]


def _point_mesh(points: np.ndarray) -> TexturedMesh:
    """Points as a mesh that pybullet collides as their convex hull: a fan of triangles
    that uses every point (degenerate faces; only the vertices matter to a convex shape)."""
    n = len(points)
    faces = np.stack([np.zeros(n - 2, dtype=np.int64), np.arange(1, n - 1), np.arange(2, n)], axis=1)
    return TexturedMesh(np.asarray(points, dtype=np.float64), np.zeros((1, 2)), faces, np.zeros_like(faces),
                        np.zeros(len(faces), dtype=np.int64), ["hull"])


def _scanned_mesh(item: ItemInfo):
    """The scan, scaled to the item's size, centred on its robust box and decimated."""
    try:
        mesh = read_obj(item.mesh)  # type: ignore[arg-type]
    except MeshError as exc:
        raise ItemError(f"item {item.name}: {exc}") from exc
    lo, hi = _robust_box(mesh)
    scale = max(item.dimensions) / float(np.max(hi - lo))
    mesh = transformed(mesh, scale, -(lo + hi) / 2)
    return decimate(mesh, MAX_FACES)


def _robust_box(mesh) -> tuple[np.ndarray, np.ndarray]:
    """The 1st and 99th percentile of the used vertices along each axis (a scan's stray
    spikes left out)."""
    used = mesh.vertices[np.unique(mesh.faces)]
    return np.percentile(used, 1, axis=0), np.percentile(used, 99, axis=0)


def _robust_extent(mesh) -> tuple[float, float, float]:
    """The scan's size along its own axes, which need not be in `info.json`'s order (the
    table cloth's 40 cm runs along the scan's x, `info.json` lists it second)."""
    lo, hi = _robust_box(mesh)
    return tuple(float(v) for v in hi - lo)  # type: ignore[return-value]


def _hull_points(obj_file: str) -> list[np.ndarray]:
    """The vertices of each object (`o` line) of V-HACD's output, one array per hull."""
    hulls: list[list[list[float]]] = [[]]
    with open(obj_file) as f:
        for line in f:
            if line.startswith("o ") and hulls[-1]:
                hulls.append([])
            elif line.startswith("v "):
                hulls[-1].append([float(x) for x in line.split()[1:4]])
    return [np.asarray(h) for h in hulls if len(h) >= 4]


def _backed(mesh, hulls: list[np.ndarray]):
    """The visual mesh with each collision hull, `BACKING_INSET` inwards, behind it."""
    for points in hulls:
        try:
            faces = convex_hull(points)
        except HullError:  # a flat hull has no inside to show
            continue
        # points inside the hull stay in the mesh unused: write_obj writes only the vertices faces use
        mesh = with_untextured(mesh, inset(points, faces, BACKING_INSET), faces)
    return mesh


def _baked(item: ItemInfo, mesh):
    """The mesh with its textures in one atlas; faces no camera saw in the product's colour."""
    photo = cv2.imread(item.photo, cv2.IMREAD_COLOR)
    fallback = dominant_colour(cv2.cvtColor(photo, cv2.COLOR_BGR2RGB)) if photo is not None else (128, 128, 128)
    try:
        return bake_atlas(mesh, ATLAS_TILE, fallback_rgb=fallback)
    except MeshError as exc:
        raise ItemError(f"item {item.name}: {exc}") from exc


def _proxy_visual(item: ItemInfo):
    dims = sorted(item.dimensions)
    if item.name in CYLINDER_PROXIES:
        # the odd one out of the three dimensions is the axis; the two alike the diameters
        gaps = [dims[1] - dims[0], dims[2] - dims[1]]
        if gaps[0] <= gaps[1]:
            mesh = cylinder_mesh(dims[0], dims[1], dims[2])
        else:
            mesh = cylinder_mesh(dims[1], dims[2], dims[0])
    else:
        mesh = box_mesh(tuple(item.dimensions))  # type: ignore[arg-type]
    photo, _ = _product_photo(item)
    photo = cv2.resize(photo, (PROXY_TEXTURE, PROXY_TEXTURE), interpolation=cv2.INTER_AREA)
    return mesh, cv2.cvtColor(photo, cv2.COLOR_BGR2RGB)


def _product_photo(item: ItemInfo) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The item's photo (BGR) cropped to the product out of the black backdrop, and the
    crop's (first row, first column, rows, columns) in the photo."""
    photo = cv2.imread(item.photo, cv2.IMREAD_COLOR)
    if photo is None:
        raise ItemError(f"item {item.name}: {item.photo}: not a readable image")
    lit = np.argwhere(photo.max(axis=2) > 40)
    (r0, c0), (r1, c1) = (lit.min(axis=0), lit.max(axis=0)) if len(lit) else ((0, 0), np.subtract(photo.shape[:2], 1))
    return photo[r0:r1 + 1, c0:c1 + 1], (int(r0), int(c0), int(r1 - r0 + 1), int(c1 - c0 + 1))


def seal_tag(item: ItemInfo) -> SealTag | None:
    """Where a cup seals on a porous box proxy (`SEAL_TAGS`), on its +z face, which shows
    the cropped photo as a top view (`box_mesh`: the photo's columns run along +x, its rows
    along -y); None for every other item."""
    corners = SEAL_TAGS.get(item.name)
    if corners is None or item.mesh is not None or item.name in CYLINDER_PROXIES:
        return None
    _, (r0, c0, rows, cols) = _product_photo(item)
    sx, sy, sz = (d / 2 for d in item.dimensions)
    polygon = tuple((float(-sx + 2 * sx * (c - c0) / cols), float(sy - 2 * sy * (r - r0) / rows))
                    for c, r in corners)
    return SealTag(polygon, float(sz))


def _convex_decomposition(visual: str, collision: str, log_file: str) -> None:
    """pybullet's V-HACD, its console output sent to the log file."""
    client = p.connect(p.DIRECT)
    try:
        with _stdout_to(log_file + ".stdout"):
            p.vhacd(visual, collision, log_file, physicsClientId=client, **VHACD)
    finally:
        p.disconnect(client)
    if not os.path.exists(collision) or os.path.getsize(collision) == 0:
        raise ItemError(f"convex decomposition of {visual} wrote nothing (see {log_file})")


class _stdout_to:
    """Send file descriptor 1 (C code's printf) to a file for a while."""

    def __init__(self, path: str) -> None:
        self.path = path

    def __enter__(self):
        import sys
        sys.stdout.flush()
        self.saved = os.dup(1)
        self.file = open(self.path, "w")
        os.dup2(self.file.fileno(), 1)
        return self

    def __exit__(self, *exc):
        os.dup2(self.saved, 1)
        os.close(self.saved)
        self.file.close()
        return False


def urdf_text(name: str, mass: float, visual: str, collision: str) -> str:
    """A one-link URDF of a mesh; pybullet computes the inertia from the collision shape."""
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="{mass:.4f}"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><mesh filename="{visual}"/></geometry></visual>
    <collision><geometry><mesh filename="{collision}"/></geometry></collision>
  </link>
</robot>
"""


def prepare_all(items: list[ItemInfo], progress=None) -> list[tuple[ItemInfo, PreparedItem | ItemError]]:
    """Prepare every item; a failing one is reported, not raised (`progress(i, n, name)`)."""
    out: list[tuple[ItemInfo, PreparedItem | ItemError]] = []
    for i, item in enumerate(items):
        if progress:
            progress(i, len(items), item.name)
        try:
            out.append((item, prepare(item)))
        except ItemError as exc:
            out.append((item, exc))
    return out
