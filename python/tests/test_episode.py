from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import hoiprior
from hoiprior import _native


def test_egodex_episode_arrays(egodex_file: Path) -> None:
    ep = hoiprior.load_episode(egodex_file)
    assert ep.id == "egodex/basic_pick_place/3"
    assert ep.source == "egodex"
    assert ep.fps == pytest.approx(30.0)
    assert ep.timestamps_ns.shape == (60,)
    assert ep.timestamps_ns.dtype == np.int64
    assert np.all(np.diff(ep.timestamps_ns) > 0)
    for side in ("left", "right"):
        h = ep.hands[side]
        assert h.keypoints.shape == (60, 21, 3)
        assert h.confidence.shape == (60, 21)
        assert h.valid.all()
        # Wrist → middle MCP of the generated hand: 9 cm, in metres.
        d = np.linalg.norm(h.keypoints[:, 9] - h.keypoints[:, 0], axis=-1)
        assert np.allclose(d, 0.09, atol=0.002)
    # z up: the hands are below the head camera.
    assert ep.camera is not None
    assert ep.camera.poses.shape == (60, 4, 4)
    assert np.all(ep.hands["left"].keypoints[:, 0, 2] < ep.camera.poses[:, 2, 3])
    assert ep.instruction == "Pick up the mug from the table with the right hand."
    assert ep.camera.calibrations[0]["model"] == "pinhole"
    assert any("video" in w for w in ep.warnings)


def test_hot3d_quest3_sample(quest3_clip: Path) -> None:
    ep = hoiprior.load_episode(quest3_clip)
    assert len(ep) == 15
    assert ep.hands["left"].valid.sum() == 15 and ep.hands["right"].valid.sum() == 15
    names = {o.name for o in ep.objects}
    assert {"mouse", "keyboard", "mug_white"} <= names
    mug = next(o for o in ep.objects if o.name == "mug_white")
    assert mug.mesh is None and "library" in (mug.mesh_missing_reason or "")
    mouse = next(o for o in ep.objects if o.name == "mouse")
    assert mouse.mesh is not None and mouse.mesh["vertices"] > 0
    # Objects rest on a table below the headset (z up after conversion from y up).
    assert np.all(mouse.poses[:, 2, 3] < ep.camera.poses[:, 2, 3])  # type: ignore[union-attr]


def test_hot3d_aria_sample(aria_clip: Path) -> None:
    ep = hoiprior.load_episode(aria_clip)
    assert len(ep) == 68
    assert ep.camera is not None
    assert ep.camera.calibrations[0]["label"] == "camera-rgb"
    assert not np.isnan(ep.camera.poses).any()


def test_mcap_round_trip_keeps_counts(egodex_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "ep.mcap"
    hoiprior.convert(egodex_file, out)
    a = hoiprior.inspect(egodex_file)
    b = hoiprior.inspect(out)
    assert b["source"] == "mcap" and b["origin"] == "egodex"
    assert a["frames"] == b["frames"]
    assert a["hands"] == b["hands"]
    ep = hoiprior.load_episode(out)
    ref = hoiprior.load_episode(egodex_file)
    np.testing.assert_allclose(ep.hands["right"].keypoints, ref.hands["right"].keypoints)


def test_grab_original_pickled_file_is_flattened(tmp_path: Path) -> None:
    n = 50
    d = tmp_path / "s1"
    d.mkdir()
    p = d / "mug_drink_1.npz"
    params = {"transl": np.zeros((n, 3), np.float32), "global_orient": np.zeros((n, 3), np.float32)}
    hand = {"params": {**params, "fullpose": np.zeros((n, 45), np.float32), "hand_pose": np.zeros((n, 24), np.float32)}, "vtemp": "tools/x.ply"}
    np.savez(
        p,
        framerate=np.array(120.0),
        obj_name=np.array("mug"),
        motion_intent=np.array("drink"),
        sbj_id=np.array("s1"),
        rhand=np.array(hand, dtype=object),
        lhand=np.array(hand, dtype=object),
        object=np.array({"params": params, "object_mesh": "tools/object_meshes/contact_meshes/mug.ply"}, dtype=object),
        contact=np.array({"object": np.zeros((n, 10), np.int8)}, dtype=object),
    )
    # The Rust reader alone refuses it with a clear message.
    with pytest.raises(hoiprior.NeedsInputError, match="flatten"):
        _native.load_episode_arrays(p)
    ep = hoiprior.load_episode(p)
    assert len(ep) == n
    assert ep.instruction == "drink the mug"
    assert ep.objects[0].name == "mug"
    assert ep.hands["right"].valid.sum() == 0  # keypoints need MANO
    assert any("MANO" in w for w in ep.warnings)


def test_grab_flat_fixture(tmp_path: Path) -> None:
    p = tmp_path / "seq.npz"
    _native.write_grab_fixture(p, frames=30)
    ep = hoiprior.load_episode(p)
    assert len(ep) == 30 and ep.fps == 120.0


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="missing.hdf5"):
        hoiprior.load_episode(tmp_path / "missing.hdf5")
    bad = tmp_path / "x.txt"
    bad.write_text("hello")
    with pytest.raises(hoiprior.UnknownSourceError, match="x.txt"):
        hoiprior.load_episode(bad)
    trunc = tmp_path / "t.hdf5"
    trunc.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 10)
    with pytest.raises(hoiprior.CorruptFileError, match="t.hdf5"):
        hoiprior.load_episode(trunc)
    mm = tmp_path / "mm.hdf5"
    _native.write_egodex_fixture(mm, frames=10, millimetres=True)
    with pytest.raises(hoiprior.InvalidInputError, match="millimetres"):
        hoiprior.load_episode(mm)
    assert issubclass(hoiprior.InvalidInputError, hoiprior.HoipriorError)


def test_channel_schemas_are_generated_files() -> None:
    import json

    gen = Path(__file__).resolve().parents[2] / "schemas" / "generated"
    for name, text in _native.channel_schemas().items():
        on_disk = json.loads((gen / f"{name}.json").read_text())
        assert on_disk == json.loads(text), name


def test_recording_reads_with_the_python_mcap_library(quest3_clip: Path, tmp_path: Path) -> None:
    """Our MCAP files interoperate with the reference Python reader (`mcap` on PyPI)."""
    import json as _json

    from mcap.reader import make_reader

    out = tmp_path / "q.mcap"
    hoiprior.convert(quest3_clip, out)
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name for s in summary.schemas.values()}
        assert {"hoiprior.HandFrame", "foxglove.FrameTransform", "foxglove.CameraCalibration"} <= schemas
        counts: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/hands/left" and counts[channel.topic] == 1:
                rec = _json.loads(message.data)
                assert len(rec["keypoints"]) == 21 and message.log_time == rec["timestamp_ns"]
        assert counts["/hands/left"] == counts["/hands/right"] == 15
        meta = list(reader.iter_metadata())
        assert meta[0].name == "hoiprior.episode"
        assert _json.loads(meta[0].metadata["episode_meta"])["id"] == "hot3d/P0002_273c2819"
        attachments = sorted(a.name for a in reader.iter_attachments())
        assert len(attachments) == 4 and all(a.startswith("mesh/") for a in attachments)
