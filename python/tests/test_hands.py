from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior.hands import HandModel
from hoiprior.mano import convert_mano

from .conftest import SHARED


def test_open_hand_dimensions_and_fingerpads() -> None:
    h = HandModel("open", "right")
    assert h.num_articulation == 45
    k = h.forward(articulation=np.zeros(45))["keypoints"]
    assert 0.18 < np.linalg.norm(k[12] - k[0]) < 0.19
    assert set(h.fingerpads) == {"thumb", "index", "middle", "ring", "little", "palm"}
    assert h.faces.max() < len(h.rest_vertices)
    assert h.joint_names[0] == "wrist" and len(h.joint_names) == 16


def test_fit_recovers_forward_keypoints() -> None:
    h = HandModel("open", "left")
    rng = np.random.default_rng(0)
    art = h.rest_articulation + rng.normal(0, 0.15, 45)
    truth = h.forward([0.5, -1.0, 2.0], [0.2, 0.1, 0.9], art)["keypoints"]
    fit = h.fit(truth, sequence=False)
    back = h.forward(fit.global_rotation[0], fit.translation[0], fit.articulation[0])["keypoints"]
    assert np.mean(np.linalg.norm(back - truth, axis=1)) < 1e-3
    assert fit.observed[0] == 21


def test_umetrack_fits_hot3d_keypoints() -> None:
    clip = SHARED / "hot3d" / "Quest3" / "P0002_273c2819"
    if not clip.exists():
        pytest.skip("shared fixtures missing")
    ep = hoiprior.load_episode(clip)
    profile = clip / "umetrack_hand_user_profile.json"
    for side in ("left", "right"):
        h = HandModel(f"umetrack:{profile}", side)
        fit = h.fit(ep.hands[side].keypoints, fps=ep.fps)
        assert np.all(fit.mean_error < 1e-3), fit.mean_error
        # The open hand, a different skeleton, still fits a real hand to about a centimetre.
        o = HandModel("open", side).fit(ep.hands[side].keypoints, fps=ep.fps)
        assert np.all(o.mean_error < 0.015), o.mean_error


def test_mano_pickle_to_fit(tmp_path: Path) -> None:
    """A synthetic pickle with MANO's exact layout goes through the converter into the Rust model."""
    open_hand = HandModel("open", "right")
    rng = np.random.default_rng(1)
    verts = open_hand.rest_vertices[np.linspace(0, len(open_hand.rest_vertices) - 1, 778).astype(int)]
    pivots = open_hand.forward(articulation=np.zeros(45))["joint_frames"][:, :3, 3]
    jreg = np.zeros((16, 778))
    for j, p in enumerate(pivots):
        near = np.argsort(np.linalg.norm(verts - p, axis=1))[:6]
        jreg[j, near] = 1 / 6
    weights = np.zeros((778, 16))
    weights[np.arange(778), np.argmin(np.linalg.norm(verts[:, None] - pivots[None], axis=2), axis=1)] = 1.0
    parents = np.array(open_hand.joint_parents, dtype=np.int64)
    parents[0] = 4294967295
    model = {
        "v_template": verts,
        "f": rng.integers(0, 778, (1538, 3)).astype(np.uint32),
        "shapedirs": rng.normal(0, 1e-3, (778, 3, 10)),
        "posedirs": rng.normal(0, 1e-4, (778, 3, 135)),
        "J_regressor": jreg,
        "weights": weights,
        "kintree_table": np.stack([parents, np.arange(16)]),
        "hands_components": np.eye(45),
        "hands_mean": np.zeros(45),
        "hands_coeffs": np.zeros((3, 45)),
    }
    pkl = tmp_path / "MANO_RIGHT.pkl"
    pkl.write_bytes(pickle.dumps(model, protocol=2))
    npz = convert_mano(pkl, tmp_path / "MANO_RIGHT.npz")
    for spec in (f"mano:{npz}", f"mano:{npz},pca=12,flat=false"):
        h = HandModel(spec, "right")
        art = np.full(h.num_articulation, 0.1)
        truth = h.forward([0.3, 0.2, -0.4], [0.0, 0.1, 0.8], art)["keypoints"]
        fit = h.fit(truth, sequence=False)
        assert fit.mean_error[0] < 1e-3, (spec, fit.mean_error)
    with pytest.raises(hoiprior.InvalidInputError, match="nope.npz"):
        HandModel(f"mano:{tmp_path / 'nope.npz'}")
