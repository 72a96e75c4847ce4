"""Pinhole cameras in pybullet: OpenCV intrinsics to OpenGL matrices and back.

pybullet renders with OpenGL conventions (camera looks down -z, y up); the HAL and
perception use OpenCV's (x right, y down, z forward). `cam_to_world` returned here is
in OpenCV convention, and depth is metres along the optical axis, as a RealSense gives.
"""
from __future__ import annotations

import numpy as np
from sim.pb import p

from sim.layout import CameraSpec

GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def projection_matrix(spec: CameraSpec) -> list[float]:
    """OpenGL projection for fx, fy, cx, cy (column-major, as pybullet takes it)."""
    w, h, n, f = spec.width, spec.height, spec.near, spec.far
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * spec.fx / w
    P[0, 2] = 1.0 - 2.0 * (spec.cx + 0.5) / w
    P[1, 1] = 2.0 * spec.fy / h
    P[1, 2] = 2.0 * (spec.cy + 0.5) / h - 1.0
    P[2, 2] = -(f + n) / (f - n)
    P[2, 3] = -2.0 * f * n / (f - n)
    P[3, 2] = -1.0
    return P.T.reshape(-1).tolist()


def view_matrix(spec: CameraSpec) -> list[float]:
    return list(p.computeViewMatrix(spec.eye, spec.target, spec.up))


def cam_to_world(spec: CameraSpec) -> np.ndarray:
    """4x4 OpenCV-convention camera-to-world transform of the camera."""
    V = np.asarray(view_matrix(spec)).reshape(4, 4).T  # world -> GL camera
    return np.linalg.inv(V) @ GL_TO_CV


def intrinsics_matrix(spec: CameraSpec) -> np.ndarray:
    return np.array([[spec.fx, 0.0, spec.cx], [0.0, spec.fy, spec.cy], [0.0, 0.0, 1.0]])


def render(client: int, spec: CameraSpec, rng: np.random.Generator | None = None,
           light_direction: tuple[float, float, float] | None = None,
           segmentation: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Colour (H,W,3 uint8) and depth (H,W float32 metres, 0 beyond `far`), lit from
    `light_direction` (default: the camera's own, `spec.light_direction`).

    With a `segmentation` list, the body id of each pixel (H,W int, -1 for none) is
    appended to it."""
    _, _, rgba, zbuf, seg = p.getCameraImage(
        spec.width, spec.height, view_matrix(spec), projection_matrix(spec),
        renderer=p.ER_TINY_RENDERER, shadow=0,
        lightDirection=spec.light_direction if light_direction is None else light_direction,
        flags=0 if segmentation is not None else p.ER_NO_SEGMENTATION_MASK, physicsClientId=client,
    )
    if segmentation is not None:
        segmentation.append(np.asarray(seg, dtype=np.int64).reshape(spec.height, spec.width) & ((1 << 24) - 1))
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(spec.height, spec.width, 4)
    z = np.asarray(zbuf, dtype=np.float64).reshape(spec.height, spec.width)
    n, f = spec.near, spec.far
    depth = (f * n / (f - (f - n) * z)).astype(np.float32)
    depth[z >= 0.9999] = 0.0  # nothing there: a missing reading, as a real sensor gives
    if spec.depth_noise > 0 and rng is not None:
        noisy = depth + rng.normal(0.0, spec.depth_noise, depth.shape).astype(np.float32)
        depth = np.where(depth > 0, noisy, 0.0).astype(np.float32)
    return np.ascontiguousarray(rgba[:, :, :3]), depth
