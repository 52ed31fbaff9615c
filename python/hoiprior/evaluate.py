"""The evaluation harnesses from Python: ``hoi eval transitions|lift|align|propagate DIR``.

Each runs one stage on every synthetic episode with ground truth in ``dir`` (``<id>.truth.json``
beside ``<id>.mcap`` or ``<id>.hdf5``, as ``hoi synth`` writes them; searched one folder deep
too) and scores it against the truth. Each returns the report ``hoi eval … --json`` prints, as
a dict. One bad episode never stops an evaluation: its error is kept in the report's
``"errors"``. A bad option, or a folder that is missing or holds no episodes with truth, raises
:class:`hoiprior.InvalidInputError`; any other failure :class:`hoiprior.HoipriorError`.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from . import _native

#: Articulation noise (radians, standard deviation per joint axis) that :func:`eval_align`
#: adds to the IK fit by default.
POSE_NOISE_RAD: float = _native.POSE_NOISE_RAD


def eval_transitions(dir: str | os.PathLike[str], mode: str = "both", tolerance: int = 5) -> dict[str, Any]:
    """Precision, recall and F1 of transition detection (stage ``transitions``).

    ``mode``: ``"paper"``, ``"default"`` or ``"both"``. A detection within ``tolerance`` frames
    of a true transition (or inside its grasp dwell) is correct. Returns ``{"dir",
    "tolerance_frames", "modes": {mode: summary}, "errors"}``; a summary counts ``episodes``
    and the true / false positives and misses with their ``precision``, ``recall`` and ``f1``.
    """
    result: dict[str, Any] = json.loads(_native.eval_transitions(os.fspath(dir), mode, int(tolerance)))
    return result


def eval_lift(dir: str | os.PathLike[str], **config: Any) -> dict[str, Any]:
    """Shape and pose accuracy of stage ``lift`` at each episode's true right-hand transition,
    against the true mesh at its true pose. The episodes need pixels (rendered synthetic ones).

    ``config`` sets fields of the lift config (``mesh="tsdf"``, ``depth="mvs"``, ...; an unknown
    name raises :class:`hoiprior.InvalidInputError`). Returns ``{"dir", "mesh", "rows",
    "groups", "errors"}``: a row per episode (``scores``, ``position_error_m``, extents, ...) and
    mean figures per group (``"all"``, ``"symmetric"``, ``"other"``, ``"method M"``).
    """
    # Python providers run in this interpreter's environment unless told otherwise.
    config.setdefault("python", sys.executable)
    result: dict[str, Any] = json.loads(_native.eval_lift(os.fspath(dir), json.dumps(config)))
    return result


def eval_align(
    dir: str | os.PathLike[str],
    *,
    max_offset_mm: float = 30.0,
    seed: int = 0,
    pose_noise_rad: float | None = None,
    true_hand: bool = False,
    **config: Any,
) -> dict[str, Any]:
    """Stage ``align`` on each episode's true grasp, perturbed: the object moved by a seeded
    offset of 30–100 % of ``max_offset_mm``, the hand fitted to the tracked keypoints with
    ``pose_noise_rad`` articulation noise (default :data:`POSE_NOISE_RAD`), or with
    ``true_hand=True`` started from the true hand pose (the solver's own floor; excludes
    ``pose_noise_rad``).

    ``config`` sets fields of the align config. Returns the report: ``grasps``, mean
    ``before_``/``after_penetration_cm``, ``_volume_cm3``, ``_contact_ratio`` and
    ``_true_contact``, the offset errors (``offset_error_constrained_mm``, ...), per-grasp
    ``rows`` and ``errors``.
    """
    text = _native.eval_align(
        os.fspath(dir),
        json.dumps(config),
        max_offset_mm=float(max_offset_mm),
        seed=int(seed),
        pose_noise_rad=None if pose_noise_rad is None else float(pose_noise_rad),
        true_hand=bool(true_hand),
    )
    result: dict[str, Any] = json.loads(text)
    return result


def eval_propagate(dir: str | os.PathLike[str], model: str = "open", **sections: dict[str, Any]) -> dict[str, Any]:
    """Stage ``propagate`` on each episode: the true grasp aligned, then the object carried on
    the hand's tracked motion, scored against the true object poses.

    ``sections``: optional stage configs by name (``align={...}``, ``propagate={...}``,
    ``transitions={...}``, ``export={...}``); ``model``: the hand model. Returns ``{"episodes",
    "object_error_mean_mm", "rotation_error_mean_deg", "worst_approach_penetration_cm",
    "contacts_kept", "release_within_3_frames", ..., "rows", "errors"}``.
    """
    result: dict[str, Any] = json.loads(_native.eval_propagate(os.fspath(dir), json.dumps(dict(sections)), model))
    return result
