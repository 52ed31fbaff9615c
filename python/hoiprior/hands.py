"""Hand models and inverse kinematics (Rust core, thin wrappers).

Models: ``"open"`` (the shipped open default hand), ``"mano:PATH.npz[,pca=N][,flat=false]"``
(convert the official pkl first with ``python -m hoiprior.mano``), ``"umetrack:PATH.json"``.
Poses: a global rotation vector (axis-angle about the wrist), the wrist's world position (m)
and the model's articulation (45 axis-angle values for MANO-tree models, 20 angles for
UmeTrack, or PCA coefficients).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from . import _native

__all__ = ["HandModel", "HandFit"]


@dataclass(frozen=True)
class HandFit:
    """IK result per frame: ``global_rotation`` (N, 3), ``translation`` (N, 3), ``articulation``
    (N, n); ``mean_error`` (N,) metres; ``observed`` (N,) keypoints used (0: bridged). NaN rows:
    frames that could not be fitted."""

    global_rotation: np.ndarray
    translation: np.ndarray
    articulation: np.ndarray
    mean_error: np.ndarray
    observed: np.ndarray


class HandModel:
    """A hand model for one side."""

    def __init__(self, model: str = "open", side: str = "right") -> None:
        self.model = model
        self.side = side
        info: dict[str, Any] = _native.hand_model_info(model, side)
        self.name: str = info["name"]
        self.num_articulation: int = info["num_articulation"]
        self.rest_articulation: np.ndarray = info["rest_articulation"]
        self.rest_vertices: np.ndarray = info["rest_vertices"]
        self.faces: np.ndarray = info["faces"]
        self.fingerpads: dict[str, np.ndarray] = info["fingerpads"]
        self.limits: np.ndarray = info["limits"]
        self.joint_names: list[str] = info["joint_names"]
        self.joint_parents: list[int] = info["joint_parents"]

    def forward(
        self,
        global_rotation: npt.ArrayLike = (0.0, 0.0, 0.0),
        translation: npt.ArrayLike = (0.0, 0.0, 0.0),
        articulation: npt.ArrayLike | None = None,
    ) -> dict[str, np.ndarray]:
        """Keypoints (21, 3), vertices (V, 3) and joint frames (J, 4, 4) of one pose."""
        art = self.rest_articulation if articulation is None else np.asarray(articulation, dtype=np.float64)
        g = [float(v) for v in np.asarray(global_rotation, dtype=np.float64).reshape(3)]
        t = [float(v) for v in np.asarray(translation, dtype=np.float64).reshape(3)]
        return _native.hand_forward(g, t, [float(v) for v in art.reshape(-1)], self.model, self.side)

    def fit(
        self,
        keypoints: npt.ArrayLike,
        confidence: npt.ArrayLike | None = None,
        fps: float = 30.0,
        sequence: bool = True,
    ) -> HandFit:
        """Fit to tracked keypoints (N, 21, 3) metres (NaN = missing), confidences (N, 21)."""
        k = np.ascontiguousarray(np.asarray(keypoints, dtype=np.float64))
        if k.ndim == 2:
            k = k[None]
        c = None if confidence is None else np.ascontiguousarray(np.asarray(confidence, dtype=np.float64)).reshape(k.shape[0], 21)
        d = _native.fit_hand(k, c, self.model, self.side, fps, sequence)
        return HandFit(d["global_rotation"], d["translation"], d["articulation"], d["mean_error"], d["observed"])
