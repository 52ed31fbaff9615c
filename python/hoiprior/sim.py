"""Does the hand hold the object? The simulation of ``hoiprior_core::sim`` from Python.

Two protocols (see ``docs/guide/simulation.md``):

* ``"grasptta"``: GraspTTA's (the row compared with published results): the hand fixed, the
  object (1 kg) under gravity −z for 35 steps of 1/240 s, friction 3, held below 3 cm.
* ``"strict"``: gravity along ±x, ±y and ±z of the world in turn, 240 steps (1 s) each,
  friction 0.5; held only if held in all six. 41 times the steps,
  about 8–10 times the time per grasp (benchmark).

The hand is a set of convex pieces (cell-sized patches of its mesh, split by bone), the object
its convex hull or a convex decomposition; :func:`collision_pieces` returns both as vertex
arrays with the object's mass properties, so that another engine can simulate exactly the same
bodies.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _native

__all__ = ["SimResult", "CollisionPieces", "simulate_grasp", "collision_pieces", "sim_protocol", "synth_truth_grasp"]


@dataclass(frozen=True)
class SimResult:
    """Outcome of one simulated grasp.

    ``displacements_m``: the object's centre-of-mass displacement (m) per gravity direction
    (one for ``"grasptta"``, six for ``"strict"``, in the order of ``gravity_directions``);
    ``holds``: every displacement below the threshold; ``failed_directions``: indices of the
    directions where it was not.
    """

    protocol: str
    holds: bool
    displacements_m: tuple[float, ...]
    max_displacement_m: float
    gravity_directions: tuple[tuple[float, float, float], ...]
    failed_directions: tuple[int, ...]
    steps: int
    hulls: int
    config: dict[str, Any]


@dataclass(frozen=True)
class CollisionPieces:
    """The bodies as simulated: ``hand_pieces`` (K×3 vertex arrays, world frame, each a convex
    hull), ``object_pieces`` (object frame), ``object_mass`` (``mass_kg``, ``center_of_mass``,
    ``inertia`` 3×3 about the centre of mass, ``principal_inertia``, ``principal_axes``
    quaternion ``[x, y, z, w]`` from the principal frame to the object frame)."""

    hand_pieces: list[np.ndarray]
    object_pieces: list[np.ndarray]
    object_mass: dict[str, Any]
    object_decomposed: bool
    hand_cell_m: float


def _f64(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a: Any) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def simulate_grasp(
    hand_vertices: Any,
    hand_faces: Any,
    object_vertices: Any,
    object_faces: Any,
    world_from_object: Any = None,
    *,
    protocol: str = "grasptta",
    parts: Any = None,
    model: str = "open",
    side: str = "right",
    **config: Any,
) -> SimResult:
    """Simulate one grasp: the posed hand mesh (world, metres) fixed, the object mesh (its own
    frame) at ``world_from_object`` (4×4, identity if omitted) dynamic.

    ``protocol``: ``"grasptta"`` or ``"strict"``. ``parts``: the part (bone) of each hand
    vertex; by default the bones of hand model ``model`` of ``side`` (its vertex count must
    match). ``config``: protocol fields to override (``friction``, ``steps``, ``timestep_s``,
    ``object_mass_kg``, ``gravity_m_s2``, ``success_threshold_m``, ``max_convex_hulls``).
    Raises :class:`hoiprior.InvalidInputError` on a bad mesh, pose, protocol or field.
    """
    pose = np.eye(4) if world_from_object is None else world_from_object
    text = _native.simulate_grasp(
        _f64(hand_vertices),
        _i64(hand_faces),
        _f64(object_vertices),
        _i64(object_faces),
        _f64(pose),
        None if parts is None else _i64(parts),
        protocol,
        json.dumps(config),
        model,
        side,
    )
    d = json.loads(text)
    return SimResult(
        protocol=d["protocol"],
        holds=bool(d["holds"]),
        displacements_m=tuple(float(x) for x in d["displacements_m"]),
        max_displacement_m=float(d["max_displacement_m"]),
        gravity_directions=tuple((float(g[0]), float(g[1]), float(g[2])) for g in d["gravity_directions"]),
        failed_directions=tuple(int(i) for i in d["failed_directions"]),
        steps=int(d["steps"]),
        hulls=int(d["hulls"]),
        config=d["config"],
    )


def collision_pieces(
    hand_vertices: Any,
    hand_faces: Any,
    object_vertices: Any,
    object_faces: Any,
    *,
    parts: Any = None,
    max_convex_hulls: int = 16,
    mass_kg: float = 1.0,
    model: str = "open",
    side: str = "right",
) -> CollisionPieces:
    """The convex pieces and mass properties :func:`simulate_grasp` simulates (same arguments)."""
    d = _native.sim_collision_pieces(
        _f64(hand_vertices),
        _i64(hand_faces),
        _f64(object_vertices),
        _i64(object_faces),
        None if parts is None else _i64(parts),
        max_convex_hulls,
        mass_kg,
        model,
        side,
    )
    return CollisionPieces(
        hand_pieces=list(d["hand_pieces"]),
        object_pieces=list(d["object_pieces"]),
        object_mass=json.loads(d["object_mass"]),
        object_decomposed=bool(d["object_decomposed"]),
        hand_cell_m=float(d["hand_cell_m"]),
    )


def sim_protocol(name: str = "strict") -> dict[str, Any]:
    """The parameters of protocol ``name`` (``"grasptta"`` or ``"strict"``) with its
    ``gravity_directions``."""
    result: dict[str, Any] = json.loads(_native.sim_protocol(name))
    return result


def synth_truth_grasp(seed: int = 0, index: int = 0) -> dict[str, Any]:
    """The truth grasp of synthetic episode ``index`` of ``seed`` at its first transition:
    ``hand_vertices`` (world), ``hand_faces``, ``parts``, ``object_vertices`` (object frame),
    ``object_faces``, ``world_from_object`` (4×4), ``side``, ``frame``, ``target``, ``style``."""
    result: dict[str, Any] = dict(_native.synth_truth_grasp(seed, index))
    return result
