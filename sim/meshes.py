"""Textured triangle meshes: read a multi-material OBJ, decimate it, bake one texture atlas.

pybullet's renderer takes one texture per visual shape, and the ARC 2017 scans map
three camera frames (plus a flat "occluded" colour) onto one mesh through several
materials. `bake_atlas` puts those images side by side in one picture and moves each
face's texture coordinates into its material's tile, so one visual shape shows them all.
The scans are dense (up to 24,000 faces); `decimate` clusters vertices on a grid, which
keeps the outline and every face's texture coordinates, so a 20-item scene renders fast.

Only numpy and OpenCV: no mesh library is needed at run time.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import cv2
import numpy as np


class MeshError(ValueError):
    """A mesh file that cannot be read as a textured triangle mesh (the message names it)."""


@dataclass
class TexturedMesh:
    """Triangles with per-corner texture coordinates.

    `faces` index `vertices` (F x 3), `face_uvs` index `uvs` (F x 3), `face_material`
    names each face's material by its index in `materials`; `textures` maps a material
    to its image file (absent for a material without a picture).
    """

    vertices: np.ndarray  # V x 3 float64, metres
    uvs: np.ndarray  # T x 2 float64
    faces: np.ndarray  # F x 3 int
    face_uvs: np.ndarray  # F x 3 int
    face_material: np.ndarray  # F int
    materials: list[str]
    textures: dict[str, str] = field(default_factory=dict)

    @property
    def extent(self) -> np.ndarray:
        used = self.vertices[np.unique(self.faces)]
        return used.max(axis=0) - used.min(axis=0)


def read_obj(path: str) -> TexturedMesh:
    """A Wavefront OBJ with its MTL's `map_Kd` textures; polygons are fanned into triangles."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    verts: list[list[float]] = []
    uvs: list[list[float]] = []
    faces: list[list[int]] = []
    face_uvs: list[list[int]] = []
    face_mat: list[int] = []
    materials: list[str] = []
    mtl_files: list[str] = []
    current = -1
    try:
        for line in lines:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                uvs.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                corners = [c.split("/") for c in line.split()[1:]]
                vi = [int(c[0]) for c in corners]
                ti = [int(c[1]) if len(c) > 1 and c[1] else 0 for c in corners]
                for k in range(1, len(vi) - 1):
                    faces.append([vi[0], vi[k], vi[k + 1]])
                    face_uvs.append([ti[0], ti[k], ti[k + 1]])
                    face_mat.append(current)
            elif line.startswith("usemtl "):
                name = line.split(maxsplit=1)[1].strip()
                if name not in materials:
                    materials.append(name)
                current = materials.index(name)
            elif line.startswith("mtllib "):
                mtl_files.append(line.split(maxsplit=1)[1].strip())
    except (ValueError, IndexError) as exc:
        raise MeshError(f"{path}: malformed line: {exc}") from exc
    if not verts or not faces:
        raise MeshError(f"{path}: no vertices or no faces")
    v = np.asarray(verts, dtype=np.float64)
    if not np.isfinite(v).all():
        raise MeshError(f"{path}: vertices that are not finite numbers")
    f_arr = _to_zero_based(np.asarray(faces), len(v), path, "vertex")
    if uvs and (np.asarray(face_uvs) != 0).all():
        t = np.asarray(uvs, dtype=np.float64)
        ft = _to_zero_based(np.asarray(face_uvs), len(t), path, "texture coordinate")
    else:  # no texture coordinates: every corner samples the texture's middle
        t = np.array([[0.5, 0.5]])
        ft = np.zeros_like(f_arr)
    fm = np.asarray(face_mat)
    if not materials:
        materials = ["default"]
    fm[fm < 0] = 0
    textures = {}
    base = os.path.dirname(path)
    for mtl in mtl_files:
        textures.update(_read_mtl_textures(os.path.join(base, mtl)))
    return TexturedMesh(v, t, f_arr, ft, fm, materials, {m: textures[m] for m in materials if m in textures})


def _to_zero_based(idx: np.ndarray, count: int, path: str, what: str) -> np.ndarray:
    out = np.where(idx > 0, idx - 1, count + idx)  # OBJ: 1-based, negative counts from the end
    if out.min() < 0 or out.max() >= count:
        raise MeshError(f"{path}: a face refers to {what} {int(idx.flat[np.argmax(np.abs(out))])} of {count}")
    return out.astype(np.int64)


def _read_mtl_textures(path: str) -> dict[str, str]:
    """Material name -> absolute path of its `map_Kd` image."""
    out: dict[str, str] = {}
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise MeshError(f"{path}: cannot read the material file: {exc.strerror or exc}") from exc
    name = None
    for line in lines:
        line = line.strip()
        if line.startswith("newmtl "):
            name = line.split(maxsplit=1)[1].strip()
        elif line.startswith("map_Kd ") and name is not None:
            out[name] = os.path.normpath(os.path.join(os.path.dirname(path), line.split(maxsplit=1)[1].strip()))
    return out


def decimate(mesh: TexturedMesh, max_faces: int) -> TexturedMesh:
    """Fewer faces by vertex clustering: vertices in one grid cell merge into their mean.

    The cell size grows until at most `max_faces` faces survive (faces whose corners
    merged are dropped). Texture coordinates stay per corner, so the texture follows.
    """
    if len(mesh.faces) <= max_faces:
        return mesh
    extent = float(mesh.extent.max())
    cell = extent / 200.0
    for _ in range(40):
        out = _cluster(mesh, cell)
        if len(out.faces) <= max_faces:
            return out
        cell *= 1.25
    return out


def _cluster(mesh: TexturedMesh, cell: float) -> TexturedMesh:
    keys = np.floor((mesh.vertices - mesh.vertices.min(axis=0)) / cell).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, cluster, mesh.vertices)
    verts = sums / counts[:, None]
    faces = cluster[mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    faces = faces[keep]
    # one face per set of corners (clustering folds neighbours onto each other)
    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    first = np.sort(first)
    idx = np.flatnonzero(keep)[first]
    return TexturedMesh(verts, mesh.uvs, faces[first], mesh.face_uvs[idx], mesh.face_material[idx],
                        mesh.materials, dict(mesh.textures))


def bake_atlas(mesh: TexturedMesh, tile: tuple[int, int] = (320, 240),
               fallback_rgb: tuple[int, int, int] = (128, 128, 128),
               untextured: frozenset[str] = frozenset({"occluded.jpg"})) -> tuple[TexturedMesh, np.ndarray]:
    """One RGB image holding every material's texture in a tile of a grid, and the mesh with
    its texture coordinates moved into those tiles (one material, "atlas").

    Faces no camera saw get `fallback_rgb` (a last tile of that colour): faces whose
    texture coordinates are negative (Meshlab writes -1 -1 for "none"), and faces of a
    material with no picture or whose picture is one of `untextured` (the scans'
    black `occluded.jpg`).
    """
    n = len(mesh.materials) + 1  # the last tile: the fallback colour
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    tw, th = tile
    atlas = np.zeros((rows * th, cols * tw, 3), dtype=np.uint8)
    plain = np.zeros(len(mesh.materials) + 1, dtype=bool)
    plain[-1] = True
    for m, name in enumerate([*mesh.materials, None]):
        r, c = divmod(m, cols)
        img = None
        path = mesh.textures.get(name) if name is not None else None
        if path is not None and os.path.basename(path) not in untextured:
            img = cv2.imread(path, cv2.IMREAD_COLOR)
            if img is None:
                raise MeshError(f"{path}: not a readable image")
        if img is None:
            plain[m] = True
            tile_img = np.empty((th, tw, 3), dtype=np.uint8)
            tile_img[:] = fallback_rgb
        else:
            tile_img = cv2.cvtColor(cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        atlas[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = tile_img
    corner_uv = mesh.uvs[mesh.face_uvs]  # F x 3 x 2
    material = mesh.face_material.copy()
    unseen = (corner_uv < 0).any(axis=(1, 2)) | plain[material]
    material[unseen] = len(mesh.materials)
    corner_uv = np.where(unseen[:, None, None], 0.5, np.clip(corner_uv, 0.0, 1.0))
    # OBJ texture v runs upwards from the image's bottom row; tiles are placed top-down.
    r, c = np.divmod(material, cols)
    u = (c[:, None] + corner_uv[..., 0]) / cols
    v = 1.0 - (r[:, None] + 1.0 - corner_uv[..., 1]) / rows
    uvs = np.stack([u, v], axis=-1).reshape(-1, 2)
    face_uvs = np.arange(len(uvs)).reshape(-1, 3)
    out = TexturedMesh(mesh.vertices, uvs, mesh.faces, face_uvs, np.zeros(len(mesh.faces), dtype=np.int64),
                       ["atlas"], {})
    return out, atlas


def dominant_colour(image_rgb: np.ndarray, backdrop_below: int = 40) -> tuple[int, int, int]:
    """The median colour of an image's pixels brighter than a dark backdrop (the product
    photos are shot on black)."""
    px = image_rgb.reshape(-1, 3)
    lit = px[px.max(axis=1) > backdrop_below]
    if len(lit) == 0:
        return (128, 128, 128)
    return tuple(int(v) for v in np.median(lit, axis=0))  # type: ignore[return-value]


def transformed(mesh: TexturedMesh, scale: float, offset: np.ndarray) -> TexturedMesh:
    """The mesh with every vertex moved to `scale * (v + offset)`."""
    return TexturedMesh(scale * (mesh.vertices + offset), mesh.uvs, mesh.faces, mesh.face_uvs,
                        mesh.face_material, mesh.materials, dict(mesh.textures))


def slab(mesh: TexturedMesh, axis: int, low: float, high: float) -> TexturedMesh:
    """The part of the mesh between two planes across `axis` (low <= v[axis] <= high).

    A triangle that crosses a plane is cut there (its texture coordinates interpolated):
    a decimated flat scan has triangles that span the whole item, so keeping whole faces
    would give every slab the item's full length."""
    verts: list[np.ndarray] = []
    uvs: list[np.ndarray] = []
    faces: list[list[int]] = []
    materials: list[int] = []
    for tri, tri_uv, material in zip(mesh.faces, mesh.face_uvs, mesh.face_material):
        poly = [(mesh.vertices[i], mesh.uvs[t]) for i, t in zip(tri, tri_uv)]
        poly = _clip(_clip(poly, axis, low, keep_above=True), axis, high, keep_above=False)
        if len(poly) < 3:
            continue
        first = len(verts)
        verts += [v for v, _ in poly]
        uvs += [t for _, t in poly]
        for k in range(1, len(poly) - 1):  # a convex polygon as a fan
            faces.append([first, first + k, first + k + 1])
            materials.append(int(material))
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return TexturedMesh(np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(uvs, dtype=np.float64).reshape(-1, 2),
                        f, f.copy(), np.asarray(materials, dtype=mesh.face_material.dtype), list(mesh.materials),
                        dict(mesh.textures))


def _clip(poly: list, axis: int, bound: float, keep_above: bool) -> list:
    """Sutherland-Hodgman against one plane: the polygon's (vertex, uv) corners on the kept side."""
    out = []
    for (a, ta), (b, tb) in zip(poly, poly[1:] + poly[:1]):
        a_in = a[axis] >= bound if keep_above else a[axis] <= bound
        b_in = b[axis] >= bound if keep_above else b[axis] <= bound
        if a_in:
            out.append((a, ta))
        if a_in != b_in:
            t = (bound - a[axis]) / (b[axis] - a[axis])
            out.append((a + t * (b - a), ta + t * (tb - ta)))
    return out


def with_untextured(mesh: TexturedMesh, vertices: np.ndarray, faces: np.ndarray) -> TexturedMesh:
    """`mesh` and more triangles (`faces` index `vertices`) that no camera saw: their
    texture coordinates are "none" (-1), so `bake_atlas` gives them the fallback colour."""
    base = len(mesh.vertices)
    none = len(mesh.uvs)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return TexturedMesh(np.vstack([mesh.vertices, np.asarray(vertices, dtype=np.float64).reshape(-1, 3)]),
                        np.vstack([mesh.uvs, [[-1.0, -1.0]]]),
                        np.vstack([mesh.faces, faces + base]),
                        np.vstack([mesh.face_uvs, np.full_like(faces, none)]),
                        np.concatenate([mesh.face_material, np.zeros(len(faces), dtype=mesh.face_material.dtype)]),
                        list(mesh.materials), dict(mesh.textures))


def outward(mesh: TexturedMesh, weld: float = 1e-5) -> TexturedMesh:
    """`mesh` with its faces wound outwards (counter-clockwise seen from outside), which
    is what pybullet's renderer draws: it culls faces seen from behind.

    Many scans are wound inwards, wholly or in patches (the flashlight, the band-aid box):
    from above the cameras then saw through an item's top to the inside of its bottom,
    a flat patch at the floor. Faces are made consistent with their neighbours across
    shared edges (vertices within `weld` metres merged; an edge of more than two faces
    joins nothing), and each connected patch is then turned so that most of its area
    faces away from the item's centre.
    """
    _, welded = np.unique(np.round(mesh.vertices / weld).astype(np.int64), axis=0, return_inverse=True)
    patch, flip = _consistent_patches(welded.ravel()[mesh.faces])
    faces = np.where(flip[:, None], mesh.faces[:, ::-1], mesh.faces)
    face_uvs = np.where(flip[:, None], mesh.face_uvs[:, ::-1], mesh.face_uvs)
    v = mesh.vertices[faces]
    normal = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    centre = mesh.vertices[np.unique(mesh.faces)].mean(axis=0)
    facing = ((v.mean(axis=1) - centre) * normal).sum(axis=1)  # > 0: away from the centre (area-weighted)
    for p in np.unique(patch):
        members = patch == p
        if facing[members].sum() < 0:
            faces[members] = faces[members][:, ::-1]
            face_uvs[members] = face_uvs[members][:, ::-1]
    return TexturedMesh(mesh.vertices, mesh.uvs, faces, face_uvs, mesh.face_material, list(mesh.materials),
                        dict(mesh.textures))


def _consistent_patches(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For faces `f` (F x 3, welded vertex indices): each face's patch (faces joined
    through edges of exactly two faces) and whether to turn it to agree with the patch's
    first face (two faces agree when they run their shared edge in opposite directions)."""
    n_faces = len(f)
    heads = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])  # directed edges of face k: (f0,f1), (f1,f2), (f2,f0)
    tails = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    owner = np.tile(np.arange(n_faces), 3)
    key = np.minimum(heads, tails) * (int(f.max()) + 1) + np.maximum(heads, tails)
    order = np.argsort(key, kind="stable")
    k_sorted = key[order]
    starts = np.flatnonzero(np.r_[True, k_sorted[1:] != k_sorted[:-1]])
    sizes = np.diff(np.r_[starts, len(order)])
    neighbours: list[list[tuple[int, bool]]] = [[] for _ in range(n_faces)]
    for s0 in starts[sizes == 2]:
        e0, e1 = order[s0], order[s0 + 1]
        same = bool(heads[e0] == heads[e1])  # the same direction in both: one of them is turned
        a, b = int(owner[e0]), int(owner[e1])
        neighbours[a].append((b, same))
        neighbours[b].append((a, same))
    flip = np.zeros(n_faces, dtype=bool)
    patch = np.full(n_faces, -1)
    for seed in range(n_faces):
        if patch[seed] >= 0:
            continue
        patch[seed] = seed
        stack = [seed]
        while stack:
            k = stack.pop()
            for j, same in neighbours[k]:
                if patch[j] < 0:
                    patch[j] = seed
                    flip[j] = flip[k] ^ same
                    stack.append(j)
    return patch, flip


def write_obj(mesh: TexturedMesh, path: str, texture_file: str | None = None) -> None:
    """Write the mesh (vertices, texture coordinates, faces) and, with `texture_file`, an MTL
    beside it naming that image as the one material's `map_Kd`."""
    stem = os.path.splitext(os.path.basename(path))[0]
    used = np.unique(mesh.faces)
    remap = np.full(len(mesh.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    lines = []
    if texture_file is not None:
        lines.append(f"mtllib {stem}.mtl")
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertices[used]]
    lines += [f"vt {u:.5f} {v:.5f}" for u, v in mesh.uvs]
    if texture_file is not None:
        lines.append(f"usemtl {mesh.materials[0]}")
    normals = face_normals(mesh)  # flat shading: pybullet's renderer needs normals in the file
    lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
    f = remap[mesh.faces] + 1
    t = mesh.face_uvs + 1
    lines += [f"f {a}/{ta}/{n} {b}/{tb}/{n} {c}/{tc}/{n}"
              for n, ((a, b, c), (ta, tb, tc)) in enumerate(zip(f.tolist(), t.tolist()), start=1)]
    with open(path, "w") as out:
        out.write("\n".join(lines) + "\n")
    if texture_file is not None:
        with open(os.path.join(os.path.dirname(path), f"{stem}.mtl"), "w") as out:
            out.write(f"newmtl {mesh.materials[0]}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {texture_file}\n")


def face_normals(mesh: TexturedMesh) -> np.ndarray:
    """Unit normal of each face (right-hand rule over its corners); (0, 0, 1) where degenerate."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-12, n / np.maximum(length, 1e-12), np.array([0.0, 0.0, 1.0]))


def box_mesh(size: tuple[float, float, float]) -> TexturedMesh:
    """A box centred on the origin; every face maps the whole texture (a product photo)."""
    sx, sy, sz = (s / 2 for s in size)
    corners = np.array([[x, y, z] for z in (-sz, sz) for y in (-sy, sy) for x in (-sx, sx)], dtype=np.float64)
    quads = [(4, 5, 7, 6), (0, 2, 3, 1), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    uvs = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    faces, face_uvs = [], []
    for a, b, c, d in quads:
        faces += [[a, b, c], [a, c, d]]
        face_uvs += [[0, 1, 2], [0, 2, 3]]
    return TexturedMesh(corners, uvs, np.asarray(faces), np.asarray(face_uvs),
                        np.zeros(len(faces), dtype=np.int64), ["photo"], {})


def cylinder_mesh(diameter_x: float, diameter_y: float, height: float, segments: int = 24) -> TexturedMesh:
    """An upright (z) elliptic cylinder centred on the origin; the photo wraps its side and
    covers each cap."""
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([diameter_x / 2 * np.cos(a), diameter_y / 2 * np.sin(a)], axis=1)
    h = height / 2
    verts = np.concatenate([np.c_[ring, np.full(segments, -h)], np.c_[ring, np.full(segments, h)],
                            [[0, 0, -h], [0, 0, h]]])
    bottom_c, top_c = 2 * segments, 2 * segments + 1
    side_uv = np.array([[k / segments, 0.0] for k in range(segments + 1)] + [[k / segments, 1.0] for k in range(segments + 1)])
    cap_uv = np.c_[0.5 + 0.5 * np.cos(a), 0.5 + 0.5 * np.sin(a)]
    uvs = np.concatenate([side_uv, cap_uv, [[0.5, 0.5]]])
    s1 = segments + 1
    cap0, centre_uv = 2 * s1, 2 * s1 + segments
    faces, face_uvs = [], []
    for k in range(segments):
        n = (k + 1) % segments
        faces += [[k, n, segments + n], [k, segments + n, segments + k]]
        face_uvs += [[k, k + 1, s1 + k + 1], [k, s1 + k + 1, s1 + k]]
        faces += [[bottom_c, n, k], [top_c, segments + k, segments + n]]
        face_uvs += [[centre_uv, cap0 + n, cap0 + k], [centre_uv, cap0 + k, cap0 + n]]
    return TexturedMesh(verts, uvs, np.asarray(faces), np.asarray(face_uvs),
                        np.zeros(len(faces), dtype=np.int64), ["photo"], {})
