"""Camera geometry: input checks, back-projection, rigid transforms, projection, ARC I/O.

Conventions (shared by all of perception):

* pixel (u, v) = (column, row), 0-based, pixel centres at integer coordinates (the
  OpenCV / RealSense convention the intrinsics were calibrated in). The original ARC
  MATLAB code used 1-based indices (u = column + 1); that one-pixel shift is about
  1.5 mm at 1 m and is deliberately not reproduced.
* camera frame: x right, y down, z forward (optical axis); depth is camera-frame z.
* `cam_to_world` is 4x4 rigid, p_world = R @ p_cam + t.
* depth is float32 metres, 0 = no reading. Back-projected points at missing depth are
  NaN (not zeros): zeros would transform to the camera centre in world and look like a
  real point, NaN cannot be mistaken for one and poisons anything that forgets to mask.

Every public function validates its inputs and raises `PerceptionInputError` naming the
input and what was expected, rather than producing a wrong map.
"""
from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from perception.errors import PerceptionInputError
from perception.types import Bounds, CameraView

#: Tolerance on R @ R.T == I, det(R) == 1 and the last row (0, 0, 0, 1) of a pose.
#: Poses read from 9-digit text files are good to ~1e-7; a 0.01% scale error fails.
POSE_TOLERANCE = 1e-4

#: Depth readings above this are taken to be a units mistake (millimetres or raw
#: sensor counts passed as metres), not a real range.
MAX_PLAUSIBLE_DEPTH_M = 100.0

#: ARC depth PNGs store uint16 in units of 0.1 mm.
ARC_DEPTH_SCALE = 10000.0


# --------------------------------------------------------------------------- checks


def _as_float_array(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - exotic array-likes
        raise PerceptionInputError(f"{name}: expected a numeric array, got {type(value).__name__}") from exc
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise PerceptionInputError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def intrinsics_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3x3 pinhole camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (float64)."""
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
    return validate_K(K)


def validate_K(K: object, name: str = "K") -> np.ndarray:
    """Check that `K` is a 3x3 camera matrix and return it as float64.

    Expected: finite, fx = K[0,0] > 0, fy = K[1,1] > 0, K[1,0] = K[2,0] = K[2,1] = 0 and
    K[2,2] = 1 (skew K[0,1] is allowed). A transposed K (principal point in the last
    row) or a 4x4 projection matrix fails here instead of giving a mirrored cloud.
    """
    arr = _as_float_array(K, name)
    if arr.shape != (3, 3):
        raise PerceptionInputError(f"{name}: expected a 3x3 camera matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise PerceptionInputError(f"{name}: expected finite entries, got {arr.tolist()}")
    if not (arr[0, 0] > 0 and arr[1, 1] > 0):
        raise PerceptionInputError(
            f"{name}: expected positive focal lengths fx=K[0,0], fy=K[1,1], got {arr[0, 0]}, {arr[1, 1]}"
        )
    tol = 1e-9 * max(1.0, float(np.abs(arr).max()))
    if abs(arr[1, 0]) > tol or abs(arr[2, 0]) > tol or abs(arr[2, 1]) > tol or abs(arr[2, 2] - 1.0) > 1e-9:
        raise PerceptionInputError(
            f"{name}: expected an upper-triangular camera matrix with last row [0, 0, 1], got {arr.tolist()}"
        )
    return arr


def validate_pose(T: object, name: str = "cam_to_world", tol: float = POSE_TOLERANCE) -> np.ndarray:
    """Check that `T` is a 4x4 rigid transform and return it as float64.

    Expected: finite, last row (0, 0, 0, 1), rotation block orthonormal (|R R^T - I| <= tol)
    with det(R) = +1 (within tol). A scaled, sheared or mirrored matrix would silently
    distort every world point, so it is refused.
    """
    arr = _as_float_array(T, name)
    if arr.shape != (4, 4):
        raise PerceptionInputError(f"{name}: expected a 4x4 rigid transform, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise PerceptionInputError(f"{name}: expected finite entries")
    if np.abs(arr[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > tol:
        raise PerceptionInputError(f"{name}: expected last row [0, 0, 0, 1], got {arr[3].tolist()}")
    R = arr[:3, :3]
    ortho_err = float(np.abs(R @ R.T - np.eye(3)).max())
    if ortho_err > tol:
        raise PerceptionInputError(
            f"{name}: expected an orthonormal rotation block (|R R^T - I| <= {tol:g}), got error {ortho_err:.3g}"
        )
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > tol:
        raise PerceptionInputError(f"{name}: expected det(R) = +1 (a proper rotation), got {det:.6g}")
    return arr


def validate_depth(depth: object, name: str = "depth", max_depth: float = MAX_PLAUSIBLE_DEPTH_M) -> np.ndarray:
    """Check a depth image and return it as a C-contiguous (H, W) float32 array in metres.

    Expected: 2-D, floating point (integer images are raw sensor units, e.g. the ARC PNGs
    in 0.1 mm: convert with `load_depth_png` or value / 10000), finite, >= 0 (0 = no
    reading) and <= `max_depth`. No copy is made when the input already is float32.
    """
    if not isinstance(depth, np.ndarray):
        depth = np.asarray(depth)
    if depth.ndim != 2:
        raise PerceptionInputError(f"{name}: expected an (H, W) depth image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating):
        raise PerceptionInputError(
            f"{name}: expected floating-point metres, got dtype {depth.dtype} "
            "(raw sensor units? ARC depth PNGs are 0.1 mm: divide by 10000)"
        )
    d = np.ascontiguousarray(depth, dtype=np.float32)
    if d.size == 0:
        raise PerceptionInputError(f"{name}: expected a non-empty depth image")
    lo, hi = float(d.min()), float(d.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise PerceptionInputError(f"{name}: expected finite depth (0 for missing), found NaN or inf")
    if lo < 0:
        raise PerceptionInputError(f"{name}: expected non-negative depth (0 for missing), found minimum {lo:g}")
    if hi > max_depth:
        raise PerceptionInputError(
            f"{name}: expected metres (<= {max_depth:g}), found {hi:g}: wrong units?"
        )
    return d


def validate_color(color: object, shape: tuple[int, int] | None = None, name: str = "color") -> np.ndarray:
    """Check an (H, W, 3) uint8 RGB image (optionally of a given H, W) and return it."""
    if not isinstance(color, np.ndarray):
        color = np.asarray(color)
    if color.ndim != 3 or color.shape[2] != 3:
        raise PerceptionInputError(f"{name}: expected an (H, W, 3) RGB image, got shape {color.shape}")
    if color.dtype != np.uint8:
        raise PerceptionInputError(f"{name}: expected dtype uint8 (0..255), got {color.dtype}")
    if shape is not None and color.shape[:2] != tuple(shape):
        raise PerceptionInputError(f"{name}: expected size {tuple(shape)} to match depth, got {color.shape[:2]}")
    return color


def validate_mask(mask: object, shape: tuple[int, int], name: str = "mask") -> np.ndarray:
    """Check an (H, W) boolean mask of the given size and return it as bool."""
    if not isinstance(mask, np.ndarray):
        mask = np.asarray(mask)
    if mask.shape != tuple(shape):
        raise PerceptionInputError(f"{name}: expected shape {tuple(shape)}, got {mask.shape}")
    if mask.dtype != bool:
        if not np.issubdtype(mask.dtype, np.integer):
            raise PerceptionInputError(f"{name}: expected a boolean mask, got dtype {mask.dtype}")
        mask = mask != 0
    return mask


def validate_view(view: object, name: str = "view") -> CameraView:
    """Check every field of a CameraView; return one with float32 depth and float64 K, pose.

    Colour and depth must have the same H, W (depth registered to colour).
    """
    if not isinstance(view, CameraView):
        raise PerceptionInputError(f"{name}: expected a CameraView, got {type(view).__name__}")
    depth = validate_depth(view.depth, f"{name}.depth")
    color = validate_color(view.color, depth.shape, f"{name}.color")
    K = validate_K(view.K, f"{name}.K")
    T = validate_pose(view.cam_to_world, f"{name}.cam_to_world")
    if depth is view.depth and K is view.K and T is view.cam_to_world:
        return view
    return CameraView(color=color, depth=depth, K=K, cam_to_world=T)


def validate_bounds(bounds: object, name: str = "bounds") -> Bounds:
    """Check that `bounds` is a Bounds with finite, strictly increasing (lo, hi) pairs."""
    if not isinstance(bounds, Bounds):
        raise PerceptionInputError(f"{name}: expected a Bounds, got {type(bounds).__name__}")
    try:
        arr = bounds.as_array()
    except Exception as exc:
        raise PerceptionInputError(f"{name}: expected (lo, hi) pairs of numbers for x, y, z") from exc
    if arr.shape != (3, 2) or not np.isfinite(arr).all() or not (arr[:, 1] > arr[:, 0]).all():
        raise PerceptionInputError(f"{name}: expected finite (lo, hi) with hi > lo for x, y, z, got {arr.tolist()}")
    return bounds


# ----------------------------------------------------------------------- geometry


def normalized_rays(K: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel normalised image coordinates (x/z, y/z), each (H, W) float32.

    A point at depth d seen at pixel (u, v) is d * (xn, yn, 1) in the camera frame.
    Handles skew: yn = (v - cy) / fy, xn = (u - cx - s * yn) / fx.
    """
    K = validate_K(K)
    h, w = shape
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    yn_col = ((np.arange(h, dtype=np.float64) - cy) / fy)[:, None]
    xn_row = ((np.arange(w, dtype=np.float64) - cx) / fx)[None, :]
    xn = np.broadcast_to((xn_row - (s / fx) * yn_col).astype(np.float32), (h, w))
    yn = np.broadcast_to(yn_col.astype(np.float32), (h, w))
    return xn, yn


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (H, W, 3) float32 of a depth image; NaN where depth is 0.

    point(u, v) = depth[v, u] * K^-1 (u, v, 1). Valid-point mask: `depth > 0`
    (equivalently `np.isfinite(points[..., 0])`).
    """
    d = validate_depth(depth)
    xn, yn = normalized_rays(K, d.shape)
    z = np.where(d > 0, d, np.float32(np.nan))
    pts = np.empty(d.shape + (3,), dtype=np.float32)
    np.multiply(z, xn, out=pts[..., 0])
    np.multiply(z, yn, out=pts[..., 1])
    pts[..., 2] = z
    return pts


def _as_points(points: object, name: str) -> np.ndarray:
    if not isinstance(points, np.ndarray):
        points = np.asarray(points)
    if points.ndim < 1 or points.shape[-1] != 3:
        raise PerceptionInputError(f"{name}: expected an array of shape (..., 3), got {points.shape}")
    if not (np.issubdtype(points.dtype, np.floating) or np.issubdtype(points.dtype, np.integer)):
        raise PerceptionInputError(f"{name}: expected numeric points, got dtype {points.dtype}")
    if not np.issubdtype(points.dtype, np.floating):
        points = points.astype(np.float64)
    return points


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the rigid transform T to points (..., 3): p' = R p + t.

    float32 input stays float32 (computed in float32: sub-micrometre error at the few
    metres of a work cell); other dtypes give float64. NaN points stay NaN.
    """
    pts = _as_points(points, "points")
    T = validate_pose(T, "T")
    dtype = np.float32 if pts.dtype == np.float32 else np.float64
    R = T[:3, :3].astype(dtype)
    t = T[:3, 3].astype(dtype)
    out = pts.astype(dtype, copy=False) @ R.T
    out += t
    return out


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (e.g. world_to_cam from cam_to_world)."""
    T = validate_pose(T, "T")
    R, t = T[:3, :3], T[:3, 3]
    inv = np.eye(4)
    inv[:3, :3] = R.T
    inv[:3, 3] = -R.T @ t
    return inv


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v) of camera-frame points (..., 3), each (...) float.

    u = (fx x + s y) / z + cx, v = fy y / z + cy. Points at z <= 0 (behind or on the
    camera plane) and NaN points give NaN, so they can never land on a real pixel.
    """
    pts = _as_points(points_cam, "points_cam")
    K = validate_K(K)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        zi = np.where(z > 0, 1.0 / z, np.nan)
        u = (K[0, 0] * x + K[0, 1] * y) * zi + K[0, 2]
        v = K[1, 1] * y * zi + K[1, 2]
    return u, v


# ------------------------------------------------------------------- ARC data I/O


def load_color_png(path: str | Path) -> np.ndarray:
    """Read a colour PNG as (H, W, 3) uint8 RGB (OpenCV reads BGR; this converts)."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read colour image {path}")
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8:
        raise PerceptionInputError(f"{path}: expected an 8-bit RGB image, got shape {img.shape} dtype {img.dtype}")
    code = cv2.COLOR_BGR2RGB if img.shape[2] == 3 else cv2.COLOR_BGRA2RGB
    return cv2.cvtColor(img, code)


def load_depth_png(path: str | Path, scale: float = ARC_DEPTH_SCALE) -> np.ndarray:
    """Read a 16-bit depth PNG as (H, W) float32 metres (value / scale, 0 stays 0)."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read depth image {path}")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise PerceptionInputError(f"{path}: expected a 16-bit single-channel depth PNG, got shape {img.shape} dtype {img.dtype}")
    return img.astype(np.float32) * np.float32(1.0 / scale)


def load_matrix(path: str | Path, shape: tuple[int, ...]) -> np.ndarray:
    """Read a whitespace-separated matrix text file and check its shape."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"missing matrix file {path}")
    try:
        arr = np.loadtxt(str(path), dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise PerceptionInputError(f"{path}: expected a {shape} matrix of numbers ({exc})") from exc
    if arr.size == int(np.prod(shape)) and arr.shape != shape:
        arr = arr.reshape(shape)
    if arr.shape != tuple(shape):
        raise PerceptionInputError(f"{path}: expected a {shape} matrix, got {arr.shape}")
    return arr


def _camera_index(stem: str) -> str | None:
    m = re.search(r"-(\d+)$", stem)
    return m.group(1) if m else None


def load_arc_view(
    folder: str | Path,
    stem: str,
    pose_file: str | Path | None = None,
    K_file: str | Path | None = None,
) -> CameraView:
    """Read `<stem>.color.png`, `<stem>.depth.png`, a K file and a pose file as a CameraView.

    File names are taken relative to `folder` unless absolute. When not given:
    K_file is `camera-<N>.intrinsics.txt` for a stem ending in `-<N>` (the two-view
    layout, e.g. "input-0", "background-1"), else the folder's only `*intrinsics.txt`;
    pose_file is `camera-<N>.pose.txt` if that exists, else the identity (camera frame
    = world frame, as for the single-view data, which has no pose).
    """
    folder = Path(folder)
    idx = _camera_index(stem)
    if K_file is None:
        cand = folder / f"camera-{idx}.intrinsics.txt" if idx is not None else None
        if cand is not None and cand.exists():
            K_path = cand
        else:
            found = sorted(folder.glob("*intrinsics.txt"))
            if len(found) != 1:
                raise FileNotFoundError(f"{folder}: cannot pick an intrinsics file for {stem!r}, found {found}")
            K_path = found[0]
    else:
        K_path = folder / K_file
    pose_path = None
    if pose_file is None:
        cand = folder / f"camera-{idx}.pose.txt" if idx is not None else None
        if cand is not None and (cand.exists() or K_path.name == f"camera-{idx}.intrinsics.txt"):
            # A calibrated camera of the multi-view layout: its pose is required, never
            # silently the identity.
            if not cand.exists():
                raise FileNotFoundError(f"{folder}: missing {cand.name} (pose of camera {idx}, needed for {stem!r})")
            pose_path = cand
    else:
        pose_path = folder / pose_file
    pose = np.eye(4) if pose_path is None else load_matrix(pose_path, (4, 4))
    for suffix in (".color.png", ".depth.png"):
        if not (folder / f"{stem}{suffix}").is_file():
            raise FileNotFoundError(f"{folder}: missing {stem}{suffix}")
    color = load_color_png(folder / f"{stem}.color.png")
    depth = load_depth_png(folder / f"{stem}.depth.png")
    if color.shape[:2] != depth.shape:
        raise PerceptionInputError(
            f"{folder / stem}: colour {color.shape[:2]} and depth {depth.shape} images differ in size"
        )
    view = CameraView(color=color, depth=depth, K=load_matrix(K_path, (3, 3)), cam_to_world=pose)
    try:
        return validate_view(view, f"{folder / stem}")
    except PerceptionInputError as exc:  # say which file the bad matrix came from
        source = {"cam_to_world": pose_path, ".K": K_path}
        for key, path in source.items():
            if key in str(exc) and path is not None:
                raise PerceptionInputError(f"{exc} (read from {path})") from exc
        raise


def load_arc_scene(folder: str | Path, cameras: int = 2) -> tuple[list[CameraView], list[CameraView], Bounds]:
    """(views, backgrounds, bounds) of an ARC multi-view bin folder (the `two-view-bin` layout).

    Expects, for every camera N < `cameras`: input-N.{color,depth}.png,
    background-N.{color,depth}.png, camera-N.intrinsics.txt, camera-N.pose.txt, and
    bin-position.txt. Every missing file is named in one FileNotFoundError; a file that
    is there but malformed raises PerceptionInputError naming it.
    """
    folder = Path(folder)
    if isinstance(cameras, bool) or int(cameras) != cameras or cameras < 1:
        raise PerceptionInputError(f"cameras: expected a positive integer, got {cameras}")
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: not a directory")
    needed = ["bin-position.txt"]
    for n in range(int(cameras)):
        needed += [f"input-{n}.color.png", f"input-{n}.depth.png", f"background-{n}.color.png",
                   f"background-{n}.depth.png", f"camera-{n}.intrinsics.txt", f"camera-{n}.pose.txt"]
    missing = [name for name in needed if not (folder / name).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder}: missing {', '.join(missing)}")
    views = [load_arc_view(folder, f"input-{n}") for n in range(int(cameras))]
    backgrounds = [load_arc_view(folder, f"background-{n}") for n in range(int(cameras))]
    for n, (v, b) in enumerate(zip(views, backgrounds)):
        if v.depth.shape != b.depth.shape:
            raise PerceptionInputError(f"{folder}: input-{n} {v.depth.shape} and background-{n} {b.depth.shape} differ in size")
    return views, backgrounds, arc_bin_bounds(load_arc_bin_position(folder))


def load_arc_bin_position(folder: str | Path, file: str = "bin-position.txt") -> np.ndarray:
    """World (x, y, z) of the bin's bottom centre, from the ARC `bin-position.txt`."""
    path = Path(folder) / file
    if not path.is_file():
        raise FileNotFoundError(f"{Path(folder)}: missing {file}")
    try:
        arr = np.loadtxt(str(path), dtype=np.float64).reshape(-1)
    except ValueError as exc:
        raise PerceptionInputError(f"{path}: expected 'x y z' numbers ({exc})") from exc
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise PerceptionInputError(f"{file}: expected 'x y z', got {arr.tolist()}")
    return arr


def arc_bin_bounds(
    bin_position: np.ndarray, half_extent: tuple[float, float] = (0.3, 0.2), height: float = 0.3
) -> Bounds:
    """The ARC heightmap volume: x in bx +- 0.3, y in by +- 0.2, z in [bz, bz + 0.3].

    With the default 2 mm cells this is the original 200 x 300 map; 0.3 m is the
    original code's height cap.
    """
    b = _as_float_array(bin_position, "bin_position").reshape(-1)
    if b.shape != (3,) or not np.isfinite(b).all():
        raise PerceptionInputError(f"bin_position: expected finite (x, y, z), got {b.tolist()}")
    hx, hy = half_extent
    return Bounds(
        x=(float(b[0] - hx), float(b[0] + hx)),
        y=(float(b[1] - hy), float(b[1] + hy)),
        z=(float(b[2]), float(b[2] + height)),
    )
