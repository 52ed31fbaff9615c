"""The evaluation harnesses (``hoi eval …``) from Python, on small generated synthetic sets."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

import hoiprior
from hoiprior import _native


def _write_set(dir: Path, seed: int, indices: range, rendered: bool = False) -> list[dict]:
    """Synthetic episodes ``<id>.mcap`` with their ``<id>.truth.json`` (the ``hoi synth`` layout)."""
    dir.mkdir(parents=True, exist_ok=True)
    truths = []
    for i in indices:
        path = dir / f"ep{i}.mcap"
        if rendered:
            text = _native.write_rendered_synth_fixture(path, seed=seed, index=i)
        else:
            text = _native.write_synth_fixture(path, seed=seed, index=i)
        (dir / f"ep{i}.truth.json").write_text(text)
        truths.append(json.loads(text))
    return truths


@pytest.fixture(scope="module")
def synth_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two episodes: one at the top, one a folder deeper (``one/``, a set of its own)."""
    d = tmp_path_factory.mktemp("eval") / "set"
    _write_set(d, seed=11, indices=range(1))
    _write_set(d / "one", seed=11, indices=range(1, 2))
    return d


def test_eval_transitions_reports_each_mode(synth_set: Path) -> None:
    r = hoiprior.eval_transitions(synth_set, tolerance=5)
    assert set(r["modes"]) == {"paper", "default"}
    assert r["tolerance_frames"] == 5 and r["errors"] == []
    for s in r["modes"].values():
        assert s["episodes"] == 2
        assert 0.0 <= s["precision"] <= 1.0 and 0.0 <= s["recall"] <= 1.0
    assert set(hoiprior.eval_transitions(synth_set, mode="paper")["modes"]) == {"paper"}


def test_eval_align_scores_every_grasp(synth_set: Path) -> None:
    r = hoiprior.eval_align(synth_set, seed=3)
    assert r["grasps"] == 2 and len(r["rows"]) == 2 and r["errors"] == []
    assert math.isfinite(r["after_penetration_cm"]) and math.isfinite(r["before_penetration_cm"])
    assert r["articulation_noise_rad"] == pytest.approx(hoiprior.evaluate.POSE_NOISE_RAD)
    assert r["max_offset_m"] == pytest.approx(0.03)
    floor = hoiprior.eval_align(synth_set, max_offset_mm=10.0, true_hand=True)
    assert floor["true_hand"] is True and floor["articulation_noise_rad"] == 0.0


def test_eval_propagate_scores_every_episode(synth_set: Path) -> None:
    # One episode keeps it fast: propagation runs the aligner and the repair on every frame.
    r = hoiprior.eval_propagate(synth_set / "one")
    assert r["episodes"] == 1 and r["errors"] == []
    ((episode, score),) = r["rows"]
    assert episode == "synth-11-0001"
    assert math.isfinite(r["object_error_mean_mm"]) and r["object_error_mean_mm"] >= 0.0
    assert score["object_error_mean_mm"] == pytest.approx(r["object_error_mean_mm"])


def test_eval_lift_compares_with_the_true_mesh(tmp_path: Path) -> None:
    (truth,) = _write_set(tmp_path / "rendered", seed=7, indices=range(4, 5), rendered=True)
    r = hoiprior.eval_lift(tmp_path / "rendered")
    assert r["errors"] == []
    (row,) = r["rows"]
    assert row["episode"] == truth["id"]
    assert r["groups"]["all"]["episodes"] == 1
    assert row["position_error_m"] < 0.02


def test_bad_folders_and_options_raise_invalid_input(synth_set: Path, tmp_path: Path) -> None:
    with pytest.raises(hoiprior.InvalidInputError, match="no episodes with ground truth"):
        hoiprior.eval_transitions(tmp_path)
    with pytest.raises(hoiprior.InvalidInputError, match="no-such-folder"):
        hoiprior.eval_align(tmp_path / "no-such-folder")
    with pytest.raises(hoiprior.InvalidInputError, match="no episodes with ground truth"):
        hoiprior.eval_propagate(tmp_path)
    with pytest.raises(hoiprior.InvalidInputError, match="mode"):
        hoiprior.eval_transitions(synth_set, mode="fast")
    with pytest.raises(hoiprior.InvalidInputError, match="exclude"):
        hoiprior.eval_align(synth_set, true_hand=True, pose_noise_rad=0.1)
    with pytest.raises(hoiprior.InvalidInputError, match="pose_noise_rad"):
        hoiprior.eval_align(synth_set, pose_noise_rad=-1.0)
    with pytest.raises(hoiprior.InvalidInputError):
        hoiprior.eval_lift(synth_set, no_such_field=1)
    with pytest.raises(hoiprior.InvalidInputError):
        hoiprior.eval_propagate(synth_set, no_such_section={})
