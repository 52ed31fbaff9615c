"""Grasp generators from Python: train a tiny checkpoint on an exported prior, validate it,
sample grasps of a mesh as numpy arrays and an MCAP recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("gen")
    for i in range(2):
        src = d / f"synth-5-{i:04}.mcap"
        _native.write_synth_fixture(src, seed=5, index=i)
        hoiprior.export(src, d / "prior")
    cfg = d / "train.toml"
    cfg.write_text(
        f'[data]\ndataset = "{d / "prior"}"\ntrain_splits = ["train", "val", "test"]\n'
        '[train]\nmodels = ["flow", "sns"]\nout = "ckpt"\nbatch = 2\ncheckpoint_every = 5\n'
        "[flow]\nsteps = 5\nhidden = 32\n"
        "[sns]\nsteps = 5\nhidden = 32\ndiffusion_steps = 5\nrecognizer_steps = 5\n"
    )
    s = hoiprior.train(cfg)
    assert s["models"]["flow"]["steps_done"] == 5 and s["models"]["sns"]["steps_done"] == 5
    assert s["train_grasps"] == 2
    return d / "ckpt", d / "prior"


def test_validate_reports_every_trained_model(checkpoint: tuple[Path, Path]) -> None:
    ckpt, prior = checkpoint
    split = (prior / "manifest.jsonl").read_text().splitlines()[0].split('"split":"')[1].split('"')[0]
    r = hoiprior.validate(ckpt, prior, split=split, max_conditions=1, samples_per_condition=2)
    assert [m["model"] for m in r["models"]] == ["flow", "sns"]
    for m in r["models"]:
        assert m["samples"] + m["failed"] == 2
        assert m["penetration_depth_cm"] >= 0 and 0 <= m["contact_ratio"] <= 1
        assert m["inference_s_per_sample"] > 0
    assert r["reference"]["model"] == "prior"
    assert "penetration_depth_cm" in r["units"]
    # DDIM rows come with a DDPM baseline only; this checkpoint has none.
    r = hoiprior.validate(ckpt, prior, split=split, max_conditions=1, samples_per_condition=2, models=["flow"], ddim_steps=3)
    assert [m["model"] for m in r["models"]] == ["flow"]
    # A model the checkpoint lacks, or a name that is no model: an error naming the checkpoint.
    with pytest.raises(hoiprior.InvalidInputError, match="no ddpm model in this checkpoint"):
        hoiprior.validate(ckpt, prior, split=split, max_conditions=1, models=["ddpm"])
    with pytest.raises(hoiprior.InvalidInputError, match="unknown model"):
        hoiprior.validate(ckpt, prior, split=split, max_conditions=1, models=["dpm"])


def test_sample_returns_arrays_and_writes_a_recording(checkpoint: tuple[Path, Path], tmp_path: Path) -> None:
    ckpt, _ = checkpoint
    mesh = tmp_path / "box.obj"
    v = [(x, y, z) for x in (-0.03, 0.03) for y in (-0.03, 0.03) for z in (0.0, 0.1)]
    faces = [(1, 3, 4), (1, 4, 2), (5, 6, 8), (5, 8, 7), (1, 2, 6), (1, 6, 5), (3, 7, 8), (3, 8, 4), (1, 5, 7), (1, 7, 3), (2, 4, 8), (2, 8, 6)]
    mesh.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in faces))
    out = tmp_path / "flow.mcap"
    s = hoiprior.sample(ckpt, mesh, "pick up the box and hold it", model="flow", samples=3, seed=1, out=out)
    w = s["keypoints"].shape[1]
    assert s["keypoints"].shape == (3, w, 21, 3) and s["articulation"].shape == (3, w, 45)
    assert np.isfinite(s["keypoints"]).all()
    assert s["intent"] == "hold"
    again = hoiprior.sample(ckpt, mesh, "pick up the box and hold it", model="flow", samples=3, seed=1)
    assert np.array_equal(s["keypoints"], again["keypoints"])
    ep = hoiprior.load_episode(out)
    assert len(ep) == 3 * w and ep.instruction == "pick up the box and hold it"
    assert np.allclose(ep.hands["right"].keypoints, s["keypoints"].reshape(-1, 21, 3))
    g = hoiprior.sample(ckpt, mesh, "pick up the box to use it", model="sns", samples=2, intent="use")
    assert g["keypoints"].shape == (2, 1, 21, 3) and g["intent"] == "use"
    with pytest.raises(hoiprior.InvalidInputError, match="intent"):
        hoiprior.sample(ckpt, mesh, "x", model="sns", intent="throw")
    with pytest.raises(hoiprior.CorruptFileError, match="ddpm"):
        hoiprior.sample(ckpt, mesh, "x", model="ddpm")
