"""hoiprior.detect_transitions on generated episodes with ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> tuple[hoiprior.Episode, dict]:
    path = tmp_path_factory.mktemp("synth") / "ep.mcap"
    truth = json.loads(_native.write_synth_fixture(path, seed=3, index=1))
    return hoiprior.load_episode(path), truth


def test_default_mode_finds_the_grasp_and_nothing_else(synth: tuple[hoiprior.Episode, dict]) -> None:
    ep, truth = synth
    r = hoiprior.detect_transitions(ep)
    assert r["mode"] == "default"
    right = [t for t in r["transitions"] if t["hand"] == "right"]
    assert len(right) == 1 and not [t for t in r["transitions"] if t["hand"] == "left"]
    t = right[0]
    touch, end = truth["dwells"]["right"][0]
    assert touch <= t["frame"] <= end + 5
    assert 0.5 <= t["score"] <= 1.0
    assert t["timestamp_ns"] == int(ep.timestamps_ns[t["frame"]])
    assert t["features"]["curl_change_deg"] > 10


def test_paper_mode_and_config_fields(synth: tuple[hoiprior.Episode, dict]) -> None:
    ep, _ = synth
    paper = hoiprior.detect_transitions(ep, mode="paper")
    assert paper["mode"] == "paper"
    assert len(paper["transitions"]) > 1, "the heuristic also fires on the release and the pause"
    wide = hoiprior.detect_transitions(ep, local_window_s=2.0)
    assert wide["run_key"] != hoiprior.detect_transitions(ep)["run_key"]


def test_unknown_or_bad_config_is_a_clear_error(synth: tuple[hoiprior.Episode, dict]) -> None:
    ep, _ = synth
    with pytest.raises(hoiprior.InvalidInputError, match="local_window"):
        hoiprior.detect_transitions(ep, local_window=1.0)
    with pytest.raises(hoiprior.InvalidInputError, match="smoothing_sigma_s"):
        hoiprior.detect_transitions(ep, smoothing_sigma_s=-1.0)


def test_missing_hand_and_nan_frames(synth: tuple[hoiprior.Episode, dict], tmp_path: Path) -> None:
    ep, _ = synth
    left = hoiprior.Hand("left", np.full_like(ep.hands["left"].keypoints, np.nan), np.zeros_like(ep.hands["left"].confidence), ep.hands["left"].wrist)
    kp = ep.hands["right"].keypoints.copy()
    kp[100:103] = np.nan
    right = hoiprior.Hand("right", kp, ep.hands["right"].confidence, ep.hands["right"].wrist)
    edited = hoiprior.Episode(ep.id, ep.source, ep.fps, ep.timestamps_ns, {"left": left, "right": right}, ep.camera, ep.objects, ep.instruction, ep.meta)
    r = hoiprior.detect_transitions(edited)
    assert any(w["code"] == "hand_absent" for w in r["warnings"])
    assert r["stats"]["right"]["bridged_frames"] >= 3
    assert [t["hand"] for t in r["transitions"]] == ["right"]
