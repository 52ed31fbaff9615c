"""The rapier simulation against an independent engine (pybullet, GraspTTA's engine).

Both engines get the same bodies: the convex pieces rapier simulates for the hand (fixed) and
the object (dynamic), the object's mass, centre of mass and principal inertia
(:func:`hoiprior.collision_pieces`), and the same protocol (:func:`hoiprior.sim_protocol`):
time step, steps, gravity directions, threshold, friction. Friction: rapier combines the two
colliders' coefficients with ``Max`` (the contact gets exactly μ), Bullet multiplies them, so
here the hand gets μ and the object 1.

The grasps (61, generated here, seeded):

* 48 pinches: two 2 × 2 × 1 cm pads on opposite sides of a 4 cm cube, a cylinder (r 2.5 cm,
  h 8 cm) or a sphere (r 3 cm), pressing 1.5 or 0.5 mm in or stopping 1 or 4 mm short, centred
  or 8 mm off the centre of mass, the scene turned by one of two seeded rotations (so that the
  six world gravity directions meet the pinch at other angles);
* 3 cradles: the object resting on a plate (held against −z only);
* 10 synthetic truth grasps of the open hand (its 325–350 convex pieces; the truth grasps of
  today's synthesis do not hold, see issue 35).

Both protocols run in full on every grasp (strict: six directions, 240 steps). Prints the
displacements side by side; asserts the strict verdicts' class balance and Cohen's κ of both.

Run: ``python -m pytest -q -s python/tests/test_sim_crosscheck.py``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import pytest

import hoiprior
from hoiprior.sim import synth_truth_grasp

EPISODES = range(10)
SQUEEZES_M = (0.0015, 0.0005, -0.001, -0.004)
OFFSETS_M = (0.0, 0.008)
MARGIN = 0.0  # Bullet's convex margin inflates every piece; rapier's pieces have none


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``[x, y, z, w]`` quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _quat_of(r: np.ndarray) -> np.ndarray:
    """``[x, y, z, w]`` of a rotation matrix."""
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    return np.array([x, y, z, w])


def _rot_of(q: np.ndarray) -> np.ndarray:
    return np.array(pybullet.getMatrixFromQuaternion(list(q))).reshape(3, 3)


def _compound(client: int, pieces: list[np.ndarray], folder: Path, name: str) -> int:
    """A pybullet compound collision shape of convex pieces: each piece an OBJ file of its
    vertices (a triangle fan referencing each of them once), which Bullet makes a convex hull."""
    files = []
    for k, p in enumerate(pieces):
        f = folder / f"{name}{k}.obj"
        lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in p]
        lines += [f"f 1 {i} {i + 1}" for i in range(2, len(p))]
        f.write_text("\n".join(lines) + "\n")
        files.append(str(f))
    return int(
        pybullet.createCollisionShapeArray(
            shapeTypes=[pybullet.GEOM_MESH] * len(files), fileNames=files, meshScales=[[1, 1, 1]] * len(files), physicsClientId=client
        )
    )


def bullet_run(pieces: hoiprior.CollisionPieces, world_from_object: np.ndarray, protocol: dict[str, Any], folder: Path) -> list[float]:
    """The protocol in pybullet on the given pieces: displacement (m) of the object's centre of
    mass per gravity direction."""
    client = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.setPhysicsEngineParameter(fixedTimeStep=protocol["timestep_s"], physicsClientId=client)
        hand_shape = _compound(client, pieces.hand_pieces, folder, "hand")
        hand = pybullet.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=hand_shape, physicsClientId=client)
        pybullet.changeDynamics(
            hand, -1, lateralFriction=protocol["friction"], restitution=0.0, collisionMargin=MARGIN, physicsClientId=client
        )
        mass = pieces.object_mass
        com = np.array(mass["center_of_mass"])
        q_principal = np.array(mass["principal_axes"])
        r_principal = _rot_of(q_principal)
        # Pieces in the principal frame (centre of mass at the origin), so that the body's
        # frame is its inertial frame.
        local = [(p - com) @ r_principal for p in pieces.object_pieces]
        obj_shape = _compound(client, local, folder, "object")
        start = world_from_object[:3, :3] @ com + world_from_object[:3, 3]
        orientation = _quat_mul(_quat_of(world_from_object[:3, :3]), q_principal)
        out = []
        for g in protocol["gravity_directions"]:
            body = pybullet.createMultiBody(
                baseMass=mass["mass_kg"],
                baseCollisionShapeIndex=obj_shape,
                basePosition=start.tolist(),
                baseOrientation=orientation.tolist(),
                physicsClientId=client,
            )
            pybullet.changeDynamics(
                body,
                -1,
                lateralFriction=1.0,
                restitution=0.0,
                localInertiaDiagonal=mass["principal_inertia"],
                collisionMargin=MARGIN,
                physicsClientId=client,
            )
            pybullet.setGravity(*g, physicsClientId=client)
            for _ in range(protocol["steps"]):
                pybullet.stepSimulation(physicsClientId=client)
            end, _ = pybullet.getBasePositionAndOrientation(body, physicsClientId=client)
            out.append(float(np.linalg.norm(np.array(end) - start)))
            pybullet.removeBody(body, physicsClientId=client)
        return out
    finally:
        pybullet.disconnect(client)


def cohen_kappa(a: list[bool], b: list[bool]) -> float:
    n = len(a)
    po = sum(x == y for x, y in zip(a, b)) / n
    pa, pb = sum(a) / n, sum(b) / n
    pe = pa * pb + (1 - pa) * (1 - pb)
    return 1.0 if pe == 1.0 else (po - pe) / (1 - pe)


def _cuboid(lo: list[float], hi: list[float]) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], dtype=float)
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    return v, np.array(f)


def _cylinder(r: float, h: float, n: int = 48) -> tuple[np.ndarray, np.ndarray]:
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    v = np.vstack([np.c_[ring, np.full(n, -h / 2)], np.c_[ring, np.full(n, h / 2)], [[0, 0, -h / 2], [0, 0, h / 2]]])
    f = []
    for j in range(n):
        k = (j + 1) % n
        f += [[j, k, n + k], [j, n + k, n + j], [2 * n, k, j], [2 * n + 1, n + j, n + k]]
    return v, np.array(f)


def _sphere(r: float, nu: int = 32, nv: int = 16) -> tuple[np.ndarray, np.ndarray]:
    v = [[0.0, 0.0, -r]]
    for i in range(1, nv):
        t = np.pi * i / nv - np.pi / 2
        v += [[r * np.cos(t) * np.cos(2 * np.pi * j / nu), r * np.cos(t) * np.sin(2 * np.pi * j / nu), r * np.sin(t)] for j in range(nu)]
    v.append([0.0, 0.0, r])
    at = lambda i, j: 1 + (i - 1) * nu + j % nu  # noqa: E731
    top = len(v) - 1
    f = [[0, at(1, j + 1), at(1, j)] for j in range(nu)]
    for i in range(1, nv - 1):
        for j in range(nu):
            f += [[at(i, j), at(i, j + 1), at(i + 1, j + 1)], [at(i, j), at(i + 1, j + 1), at(i + 1, j)]]
    f += [[top, at(nv - 1, j), at(nv - 1, j + 1)] for j in range(nu)]
    return np.array(v), np.array(f)


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    return _rot_of(np.array([x, y, z, w]))


def _scenes() -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, hand vertices (world), hand faces, parts, object vertices, object faces,
    world_from_object) of every primitive grasp."""
    rng = np.random.default_rng(35)
    objects = {"cube": (_cuboid([-0.02] * 3, [0.02] * 3), 0.02), "cylinder": (_cylinder(0.025, 0.08), 0.025), "sphere": (_sphere(0.03), 0.03)}
    poses = []
    for _ in range(2):
        pose = np.eye(4)
        pose[:3, :3] = _rotation(rng)
        pose[:3, 3] = rng.uniform(-0.5, 0.5, size=3)
        poses.append(pose)
    out = []
    for name, ((ov, of), half) in objects.items():
        for squeeze in SQUEEZES_M:
            for off in OFFSETS_M:
                for k, pose in enumerate(poses):
                    w = half - squeeze
                    a, f = _cuboid([-w - 0.01, -0.01, off - 0.01], [-w, 0.01, off + 0.01])
                    b, _ = _cuboid([w, -0.01, off - 0.01], [w + 0.01, 0.01, off + 0.01])
                    hv = np.vstack([a, b]) @ pose[:3, :3].T + pose[:3, 3]
                    out.append((f"{name} {squeeze * 1e3:+.1f}mm off{off * 1e3:.0f} r{k}", hv, np.vstack([f, f + 8]), np.repeat([0, 1], 8), ov, of, pose))
        plate, pf = _cuboid([-0.05, -0.05, -half - 0.01], [0.05, 0.05, -half + 0.0002])
        out.append((f"{name} cradle", plate, pf, np.zeros(8, dtype=int), ov, of, np.eye(4)))
    for index in EPISODES:
        g = synth_truth_grasp(seed=7, index=index)
        out.append(
            (
                f"synth {index} {g['target']} {g['style']}",
                g["hand_vertices"],
                g["hand_faces"],
                g["parts"],
                g["object_vertices"],
                g["object_faces"],
                g["world_from_object"],
            )
        )
    return out


def test_rapier_and_pybullet_agree_on_the_strict_protocol(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    protocols = {name: hoiprior.sim_protocol(name) for name in ("strict", "grasptta")}
    rows = []
    tta = []
    times = [0.0, 0.0]
    for name, hv, hf, parts, ov, of, pose in _scenes():
        pieces = hoiprior.collision_pieces(hv, hf, ov, of, parts=parts)
        verdicts = {}
        for proto, cfg in protocols.items():
            t = time.perf_counter()
            r = hoiprior.simulate_grasp(hv, hf, ov, of, pose, protocol=proto, parts=parts)
            times[0] += time.perf_counter() - t
            t = time.perf_counter()
            b = bullet_run(pieces, pose, cfg, tmp_path)
            times[1] += time.perf_counter() - t
            verdicts[proto] = (list(r.displacements_m), r.holds, b, max(b) < cfg["success_threshold_m"])
        rows.append((name, *verdicts["strict"]))
        tta.append((name, *verdicts["grasptta"]))
    elapsed = time.perf_counter() - t0
    fmt = lambda d: " ".join(f"{x * 100:7.2f}" for x in d)  # noqa: E731
    print(f"\n{len(rows)} grasps, both protocols, {elapsed:.0f} s (rapier {times[0]:.0f} s, pybullet {times[1]:.0f} s)")
    kappas = {}
    for proto, table in (("grasptta", tta), ("strict", rows)):
        rapier = [row[2] for row in table]
        bullet = [row[4] for row in table]
        kappas[proto] = cohen_kappa(rapier, bullet)
        agree = sum(x == y for x, y in zip(rapier, bullet))
        print(f"{proto}: displacement per gravity direction (cm), H held / F fails: rapier | pybullet")
        for name, rd, rh, bd, bh in table:
            print(f"| {name:<30} | {fmt(rd)} | {'H' if rh else 'F'} | {fmt(bd)} | {'H' if bh else 'F'} |")
        print(
            f"{proto}: holds rapier {sum(rapier)}/{len(table)}, pybullet {sum(bullet)}/{len(table)}; "
            f"agree {agree}/{len(table)}; kappa {kappas[proto]:.3f}"
        )
    assert len(rows) >= 50
    for verdicts_of in ([row[2] for row in rows], [row[4] for row in rows]):
        share = sum(verdicts_of) / len(verdicts_of)
        assert 0.3 <= share <= 0.7, f"class balance (strict): {share:.2f} held"
    assert kappas["strict"] >= 0.7, f"Cohen's kappa (strict) {kappas['strict']:.3f}"
    assert kappas["grasptta"] >= 0.7, f"Cohen's kappa (GraspTTA) {kappas['grasptta']:.3f}"


def test_simulate_grasp_protocols_and_errors() -> None:
    cube_v, cube_f = _cuboid([-0.02] * 3, [0.02] * 3)
    a, f = _cuboid([-0.029, -0.01, -0.01], [-0.019, 0.01, 0.01])
    b, _ = _cuboid([0.019, -0.01, -0.01], [0.029, 0.01, 0.01])
    hv, hf, parts = np.vstack([a, b]), np.vstack([f, f + 8]), np.repeat([0, 1], 8)
    tta = hoiprior.simulate_grasp(hv, hf, cube_v, cube_f, parts=parts)
    assert tta.protocol == "grasptta" and tta.holds and len(tta.displacements_m) == 1 and tta.steps == 35
    strict = hoiprior.simulate_grasp(hv, hf, cube_v, cube_f, parts=parts, protocol="strict")
    assert strict.holds and len(strict.displacements_m) == 6 and strict.steps == 240 and strict.config["friction"] == 0.5
    assert strict.gravity_directions == tuple(tuple(g) for g in hoiprior.sim_protocol("strict")["gravity_directions"])
    # Frictionless, the pinch lets the cube slide out along the pads' faces: four directions fail.
    slips = hoiprior.simulate_grasp(hv, hf, cube_v, cube_f, parts=parts, protocol="strict", friction=0.0)
    assert not slips.holds and slips.failed_directions == (2, 3, 4, 5)
    pieces = hoiprior.collision_pieces(hv, hf, cube_v, cube_f, parts=parts)
    # The pads split at the 1.5 cm cells; every piece lies on the pads.
    assert len(pieces.hand_pieces) >= 2 and len(pieces.object_pieces) == 1 and pieces.object_pieces[0].shape == (8, 3)
    assert all(np.all(np.abs(p[:, 0]) >= 0.019 - 1e-7) and np.all(np.abs(p) <= 0.029 + 1e-7) for p in pieces.hand_pieces)
    assert abs(pieces.object_mass["principal_inertia"][0] - 0.04**2 / 6) < 1e-7
    for bad in (
        dict(protocol="pybullet"),
        dict(protocol="strict", steps=0),
        dict(protocol="strict", unknown_field=1),
        dict(parts=parts[:-1]),
    ):
        with pytest.raises(hoiprior.InvalidInputError):
            hoiprior.simulate_grasp(hv, hf, cube_v, cube_f, **bad)
    with pytest.raises(hoiprior.InvalidInputError, match="world_from_object"):
        hoiprior.simulate_grasp(hv, hf, cube_v, cube_f, np.eye(3), parts=parts)
    with pytest.raises(hoiprior.InvalidInputError, match="parts"):
        hoiprior.simulate_grasp(hv, hf, cube_v, cube_f)  # 16 vertices are not the open hand's
