"""hoiprior: aligned hand-object interaction priors from egocentric recordings.

Conventions (same as the Rust crates): metres, seconds, radians; timestamps in integer
nanoseconds; world frame right-handed with z up; poses are ``T_world_from_x`` 4x4 matrices;
21 hand keypoints in the order of :data:`KEYPOINT_NAMES`; NaN marks missing values.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import _native
from ._native import (
    SCHEMA_VERSION,
    CorruptFileError,
    HoipriorError,
    InvalidInputError,
    NeedsInputError,
    UnknownSourceError,
)

__version__: str = _native.__version__

KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)

__all__ = [
    "SCHEMA_VERSION",
    "KEYPOINT_NAMES",
    "Camera",
    "Episode",
    "Hand",
    "ObjectTrack",
    "HoipriorError",
    "InvalidInputError",
    "CorruptFileError",
    "UnknownSourceError",
    "NeedsInputError",
    "load_episode",
    "inspect",
    "convert",
    "detect_transitions",
    "lift",
    "align",
    "signed_distance",
    "hand_object_metrics",
    "export",
    "PriorDataset",
    "run_job",
    "qa",
    "train",
    "validate",
    "sample",
    "eval_transitions",
    "eval_lift",
    "eval_align",
    "eval_propagate",
    "simulate_grasp",
    "collision_pieces",
    "sim_protocol",
    "SimResult",
    "CollisionPieces",
]


@dataclass(frozen=True)
class Hand:
    """One hand's track: ``keypoints`` (N, 21, 3) metres, ``confidence`` (N, 21),
    ``wrist`` (N, 4, 4) ``T_world_from_wrist``; NaN / 0 where missing."""

    side: str
    keypoints: np.ndarray
    confidence: np.ndarray
    wrist: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: frames with at least one keypoint."""
        return np.any(~np.isnan(self.keypoints[..., 0]), axis=1)


@dataclass(frozen=True)
class Camera:
    """Calibrations (dicts, OpenCV axes) and per-frame ``poses`` (N, 4, 4) ``T_world_from_camera``
    of the primary camera (``calibrations[0]``)."""

    calibrations: list[dict[str, Any]]
    poses: np.ndarray


@dataclass(frozen=True)
class ObjectTrack:
    """An object: ``uid``, ``name``, ``poses`` (N, 4, 4) ``T_world_from_object``, mesh reference."""

    uid: str
    name: str
    poses: np.ndarray
    mesh: dict[str, Any] | None
    mesh_missing_reason: str | None


@dataclass(frozen=True)
class Episode:
    """An episode in our world frame (z up, metres)."""

    id: str
    source: str
    fps: float
    timestamps_ns: np.ndarray
    hands: dict[str, Hand]
    camera: Camera | None
    objects: list[ObjectTrack]
    instruction: str | None
    meta: dict[str, Any] = field(repr=False)

    def __len__(self) -> int:
        return int(self.timestamps_ns.shape[0])

    @property
    def warnings(self) -> list[str]:
        return list(self.meta.get("warnings", []))


def _is_pickled_grab(path: Path) -> bool:
    if path.suffix.lower() != ".npz" or not path.is_file():
        return False
    from .grab import is_original_grab

    return is_original_grab(path)


def load_episode(path: str | os.PathLike[str]) -> Episode:
    """Load any supported source (EgoDex ``.hdf5``, HOT3D clip folder, GRAB ``.npz``, ``.mcap``).

    Original (pickled) GRAB files are flattened on the fly into a temporary file.
    Raises :class:`InvalidInputError`, :class:`CorruptFileError`, :class:`UnknownSourceError`,
    :class:`NeedsInputError` or ``FileNotFoundError``, each naming the file.
    """
    p = Path(path)
    if _is_pickled_grab(p):
        from .grab import flatten

        with tempfile.TemporaryDirectory() as tmp:
            flat = Path(tmp) / p.parent.name / p.name
            flat.parent.mkdir()
            flatten(p, flat)
            return _episode_from_native(_native.load_episode_arrays(flat))
    return _episode_from_native(_native.load_episode_arrays(p))


def _episode_from_native(d: dict[str, Any]) -> Episode:
    meta = json.loads(d["meta_json"])
    hands = {s: Hand(s, d[s]["keypoints"], d[s]["confidence"], d[s]["wrist"]) for s in ("left", "right")}
    poses = d["camera_poses"]
    camera = Camera(meta["cameras"], poses) if meta["cameras"] or not np.all(np.isnan(poses)) else None
    objects = [
        ObjectTrack(o["uid"], o["name"], d["object_poses"][o["uid"]], o.get("mesh"), o.get("mesh_missing_reason"))
        for o in meta["objects"]
        if o["uid"] in d["object_poses"]
    ]
    return Episode(
        id=meta["id"],
        source=meta["source"],
        fps=float(meta["fps"]),
        timestamps_ns=d["timestamps_ns"],
        hands=hands,
        camera=camera,
        objects=objects,
        instruction=meta.get("instruction"),
        meta=meta,
    )


def inspect(path: str | os.PathLike[str]) -> dict[str, Any]:
    """What ``hoi inspect --json`` prints, as a dict."""
    return json.loads(_native.inspect_json(Path(path)))


def convert(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> None:
    """Convert any supported source to our canonical MCAP recording."""
    _native.convert(Path(path), Path(out))


def detect_transitions(episode: Episode, **config: Any) -> dict[str, Any]:
    """Grasp-to-manipulation transitions per hand (stage ``transitions``).

    ``config`` sets fields of the stage config (``mode="paper"`` or ``"default"``,
    ``local_window_s=1.0``, ...; see docs/reference/config.md); an unknown name raises
    :class:`InvalidInputError` naming it. Returns what ``hoi transitions --json`` prints: a dict
    whose ``"transitions"`` is a list of ``{"hand", "frame", "timestamp_ns", "score",
    "features"}``, with ``"rejected"`` candidates, per-hand ``"stats"`` and ``"warnings"``.
    """
    n = len(episode)

    def arrays(side: str) -> tuple[np.ndarray, np.ndarray]:
        h = episode.hands.get(side)
        if h is None:
            return np.full((n, 21, 3), np.nan), np.zeros((n, 21))
        return (np.ascontiguousarray(h.keypoints, dtype=np.float64), np.ascontiguousarray(h.confidence, dtype=np.float64))

    lk, lc = arrays("left")
    rk, rc = arrays("right")
    text = _native.detect_transitions(
        episode.id,
        np.ascontiguousarray(episode.timestamps_ns, dtype=np.int64),
        float(episode.fps),
        lk,
        lc,
        rk,
        rc,
        json.dumps(config),
    )
    result: dict[str, Any] = json.loads(text)
    return result


def lift(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    transitions: list[tuple[str, int]] | None = None,
    **config: Any,
) -> dict[str, Any]:
    """Lift the grasped object at each transition (stage ``lift``) and write the outputs.

    ``path`` is an episode with pixels (``.mcap`` with images, or EgoDex ``.hdf5`` with its
    ``.mp4``); ``transitions`` is ``[("right", frame), ...]`` or ``None`` for the detected ones.
    ``config`` sets fields of the stage config (``depth="mvs"``, ``mesh="tsdf"``,
    ``mask="python:my_module:my_mask"``, ``voxel_m=0.002``, ...; see docs/reference/config.md); an unknown
    name raises :class:`InvalidInputError`. Writes ``out_dir/summary.json``, a mesh (PLY, object
    frame) and a point cloud (PLY, world) per object and the masks (PNG); returns the summary:
    ``{"objects": [{"hand", "frame", "mesh", "T_world_from_object", "quality", ...}], ...}``.
    """
    # Python providers run in this interpreter's environment unless told otherwise.
    config.setdefault("python", sys.executable)
    text = _native.lift(os.fspath(path), os.fspath(out_dir), json.dumps(config), transitions)
    result: dict[str, Any] = json.loads(text)
    return result



def align(
    path: str | os.PathLike[str],
    object: str | os.PathLike[str],
    model: str = "open",
    out_dir: str | os.PathLike[str] | None = None,
    pose: Sequence[float] | None = None,
    frame: int | None = None,
    hand: str = "right",
    **config: Any,
) -> dict[str, Any]:
    """Align hand and object at each grasp (stage ``align``) and return the report.

    ``object`` is a ``hoi lift`` output folder, a mesh file (PLY/OBJ/GLB, object frame) with
    ``pose`` (``[x, y, z, qw, qx, qy, qz]``, ``T_world_from_object``), ``frame`` and ``hand``, or
    ``"episode"``: the episode's own object meshes and poses, every frame a hand touches one.
    ``config`` sets fields of the stage config (``penetration_weight=3.0``, ...; see the
    README); an unknown name raises :class:`InvalidInputError`. Writes ``out_dir/summary.json``
    when given. Returns ``{"grasps": [{"before", "after", "object_offset_m", "iterations", ...}]}``
    with penetration in cm and volumes in cm³.
    """
    pose_text = None if pose is None else ",".join(repr(float(v)) for v in pose)
    text = _native.align(
        os.fspath(path),
        os.fspath(object),
        model,
        json.dumps(config),
        None if out_dir is None else os.fspath(out_dir),
        pose_text,
        frame,
        hand,
    )
    result: dict[str, Any] = json.loads(text)
    return result


def signed_distance(points: Any, object_vertices: Any, object_faces: Any) -> Any:
    """Signed distances (m, negative inside) of ``points`` (N×3) to a closed mesh (world)."""
    import numpy as np

    return _native.signed_distance(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(object_vertices, dtype=np.float64),
        np.ascontiguousarray(object_faces, dtype=np.int64),
    )


def hand_object_metrics(
    hand_vertices: Any,
    hand_faces: Any,
    object_vertices: Any,
    object_faces: Any,
    fingerpads: dict[str, Sequence[int]] | None = None,
    contact_threshold_m: float = 0.005,
    voxel_pitch_m: float = 0.005,
) -> dict[str, Any]:
    """Per-frame hand–object metrics (DESIGN.md §7) in SI units.

    Returns ``penetration_depth_m`` (deepest hand vertex inside), ``intersection_volume_m3``
    (voxel centres inside both at ``voxel_pitch_m``), ``contact_ratio`` (share of hand vertices
    within ``contact_threshold_m``), ``in_contact``, ``fingerpad_distance_m``,
    ``fingerpads_in_contact`` and ``object_watertight``.
    """
    import numpy as np

    text = _native.hand_object_metrics(
        np.ascontiguousarray(hand_vertices, dtype=np.float64),
        np.ascontiguousarray(hand_faces, dtype=np.int64),
        np.ascontiguousarray(object_vertices, dtype=np.float64),
        np.ascontiguousarray(object_faces, dtype=np.int64),
        None if fingerpads is None else {k: [int(i) for i in v] for k, v in fingerpads.items()},
        contact_threshold_m,
        voxel_pitch_m,
    )
    result: dict[str, Any] = json.loads(text)
    return result


from .prior import PriorDataset, export  # noqa: E402  (after the core API it builds on)
from .jobs import qa, run_job  # noqa: E402
from .generators import sample, train, validate  # noqa: E402
from .sim import CollisionPieces, SimResult, collision_pieces, sim_protocol, simulate_grasp  # noqa: E402
from .evaluate import eval_align, eval_lift, eval_propagate, eval_transitions  # noqa: E402
