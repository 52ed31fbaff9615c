"""Working example providers for the ``lift`` stage (NumPy only).

Use them as ``mask="python:hoiprior.providers.examples:height_mask"`` or
``depth="python:hoiprior.providers.examples:constant_depth"``; copy one as the start of a
provider that wraps SAM3, DepthAnything3 or SAM3D (the README shows such a wrapper).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def _world_points(depth: npt.NDArray[np.floating], K: npt.NDArray[np.float64], T_world_from_camera: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = depth.astype(np.float64)
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    out: npt.NDArray[np.float64] = cam @ T_world_from_camera[:3, :3].T + T_world_from_camera[:3, 3]
    return out


def height_mask(
    rgb: npt.NDArray[np.uint8],
    depth: npt.NDArray[np.float32],
    K: npt.NDArray[np.float64],
    T_world_from_camera: npt.NDArray[np.float64],
    prompts_world: npt.NDArray[np.float64],
    prompts_px: npt.NDArray[np.float64],
    frame: int,
    radius: float = 0.12,
    clearance: float = 0.008,
) -> npt.NDArray[np.bool_]:
    """Object mask: pixels within ``radius`` of the fingertips and above the lowest surface
    seen around them (the support) by ``clearance``. A minimal stand-in for SAM3 prompted
    with the fingertip points ``prompts_px``."""
    p = _world_points(depth, K, T_world_from_camera)
    center = prompts_world.mean(axis=0)
    valid = depth > 0
    near = valid & (np.linalg.norm(p - center, axis=-1) < radius * 1.5)
    if not near.any():
        return np.zeros(depth.shape, dtype=bool)
    support = np.percentile(p[near][:, 2], 5)
    mask: npt.NDArray[np.bool_] = valid & (p[..., 2] > support + clearance) & (np.linalg.norm(p - center, axis=-1) < radius)
    return mask


def constant_depth(
    rgb: npt.NDArray[np.uint8], K: npt.NDArray[np.float64], T_world_from_camera: npt.NDArray[np.float64], frame: int, z: float = 0.8
) -> npt.NDArray[np.float32]:
    """Every pixel at ``z`` metres: the shape of a depth provider's answer, for testing a setup."""
    h = int(round(K[1, 2] * 2))
    w = int(round(K[0, 2] * 2))
    return np.full((h, w), z, dtype=np.float32)
