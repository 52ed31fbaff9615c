"""The align stage and the metrics from Python (generated fixtures, no files shipped)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


def _cube(half: float, center: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    c = np.array(center)
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float) * half + c
    # Outward-oriented triangles of the 6 faces (vertex index = 4x + 2y + z with 0/1 bits).
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = []
    for a, b, cc, d in quads:
        f += [(a, b, cc), (a, cc, d)]
    return v, np.array(f, dtype=np.int64)


def test_signed_distance_of_a_cube() -> None:
    v, f = _cube(0.05, (0.0, 0.0, 0.0))
    d = hoiprior.signed_distance(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.08], [0.06, 0.0, 0.0]]), v, f)
    assert np.allclose(d, [-0.05, 0.03, 0.01], atol=1e-6)


def test_metrics_of_a_cube_pressed_into_a_cube() -> None:
    ov, of = _cube(0.05, (0.0, 0.0, 0.0))
    hv, hf = _cube(0.01, (0.0, 0.0, 0.056))  # 4 mm into the top face
    bottom = [i for i in range(8) if hv[i, 2] < 0.05]
    m = hoiprior.hand_object_metrics(hv, hf, ov, of, fingerpads={"pad": bottom}, voxel_pitch_m=0.002)
    assert m["penetration_depth_m"] == pytest.approx(0.004, abs=1e-6)
    assert m["fingerpads_in_contact"] == ["pad"]
    assert m["contact_ratio"] == pytest.approx(0.5)
    assert m["intersection_volume_m3"] == pytest.approx(1.6e-6, rel=0.3)
    assert m["object_watertight"] is True
    with pytest.raises(hoiprior.InvalidInputError, match="face index"):
        hoiprior.hand_object_metrics(hv, hf + 10, ov, of)


def _write_ply(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = ["ply", "format ascii 1.0", f"element vertex {len(v)}", "property float x", "property float y", "property float z"]
    lines += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(repr(float(c)) for c in p) for p in v]
    lines += ["3 " + " ".join(str(int(i)) for i in t) for t in f]
    path.write_text("\n".join(lines) + "\n")


def test_align_an_episode_against_a_mesh_file(tmp_path: Path) -> None:
    ep_path = tmp_path / "synth.mcap"
    truth = json.loads(_native.write_synth_fixture(str(ep_path), seed=11, index=0))
    frame = truth["transitions"]["right"][0]
    ep = hoiprior.load_episode(ep_path)
    k = ep.hands["right"].keypoints[frame]
    # A 3 cm cube (object frame at its centre) placed between the fingertips and the palm.
    tips = k[[4, 8, 12, 16, 20]].mean(axis=0)
    center = 0.5 * (tips + k[[0, 5, 9, 13, 17]].mean(axis=0))
    v, f = _cube(0.015, (0.0, 0.0, 0.0))
    ply = tmp_path / "cube.ply"
    _write_ply(ply, v, f)
    r = hoiprior.align(ep_path, ply, pose=[*center, 1.0, 0.0, 0.0, 0.0], frame=frame, out_dir=tmp_path / "out")
    g = r["grasps"][0]
    assert g["aligned"] is True
    assert isinstance(g["polished"], bool)
    assert g["after"]["penetration_depth_cm"] < 0.3
    assert g["after"]["fingerpads_in_contact"]
    assert (tmp_path / "out" / "summary.json").exists()
    assert r["contact_threshold_m"] == 0.005
    # Always searched, never polished (align 1.2.0's polish switched off).
    searched = hoiprior.align(ep_path, ply, pose=[*center, 1.0, 0.0, 0.0, 0.0], frame=frame, polish_max_penetration_m=-1.0)
    assert searched["grasps"][0]["polished"] is False
    with pytest.raises(hoiprior.InvalidInputError, match="unknown field"):
        hoiprior.align(ep_path, ply, pose=[*center, 1.0, 0.0, 0.0, 0.0], frame=frame, no_such_option=1)
    with pytest.raises(hoiprior.InvalidInputError, match="pose"):
        hoiprior.align(ep_path, ply, frame=frame)
