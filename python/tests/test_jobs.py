"""The job runner from Python: the local executor, and the Ray executor against a local Ray
cluster with 2 workers started by the test (same dataset bytes as the local executor)."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import hoiprior

ROOT = Path(__file__).resolve().parents[2]


def demo_job(tmp: Path, name: str) -> Path:
    """jobs/demo.toml with its inputs in ``tmp/in`` and outputs under ``tmp/name``."""
    text = (ROOT / "jobs" / "demo.toml").read_text()
    text = text.replace('"../demo-out/job/episodes"', f'"{tmp / "in"}"')
    text = text.replace('"../demo-out/job/prior"', f'"{tmp / name / "prior"}"')
    text = text.replace('"../demo-out/job/store"', f'"{tmp / name / "store"}"')
    text = text.replace('"../demo-out/job/qa"', f'"{tmp / name / "qa"}"')
    job = tmp / f"{name}.toml"
    job.write_text(text)
    return job


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    pytest.importorskip("ray")
    ray_bin = Path(sys.executable).parent / "ray"
    port = free_port()
    # Ray (2.5x on) starts clusters with token authentication: the head and every client (the
    # test's driver, `hoi run`'s) read the token from RAY_AUTH_TOKEN_PATH, a file of this test.
    token = tmp_path_factory.mktemp("ray") / "auth_token"
    token.write_text(secrets.token_hex(32))
    saved = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    # A short temp dir: Ray's unix sockets live under it.
    temp = Path("/tmp") / f"hoiray{port}"
    start = [str(ray_bin), "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
             "--disable-usage-stats", f"--temp-dir={temp}"]
    started = subprocess.run(start, env=env, capture_output=True, text=True, timeout=180)
    if started.returncode != 0:
        pytest.fail(f"ray start failed ({started.returncode}):\n{started.stdout}\n{started.stderr}")
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([str(ray_bin), "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)
        if saved is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = saved


def test_local_executor_from_python(tmp_path: Path) -> None:
    job = demo_job(tmp_path, "local")
    s = hoiprior.run_job(job)
    for k in ("run_id", "tasks_run", "tasks_skipped", "tasks_failed", "episodes_ok", "episodes_failed"):
        assert k in s
    assert (s["episodes_ok"], s["episodes_failed"], s["tasks_failed"]) == (4, 0, 0)
    again = hoiprior.run_job(job)
    assert again["tasks_run"] == 0 and again["tasks_skipped"] == s["tasks_run"]
    ds = hoiprior.PriorDataset(tmp_path / "local" / "prior")
    assert len(ds) >= 4
    # The job's [qa] table wrote the report; hoiprior.qa writes one with gates.
    assert (tmp_path / "local" / "qa" / "index.html").exists() and s["qa"]["flagged"] >= 0
    r = hoiprior.qa(tmp_path / "local" / "prior", tmp_path / "qa2", fail_on=["exported<1"], views=1, image_size=64)
    assert r["summary"]["exported"] == 4 and r["gates"][0]["failed"] is False
    assert len(r["episodes"][0]["grasps"][0]["images"]) == 1
    # Per grasp ε and both protocols' verdicts; the strict one on a seeded sample of one grasp.
    held = hoiprior.qa(
        tmp_path / "local" / "prior",
        tmp_path / "qa4",
        fail_on=["held_strict>1", "held>1"],
        views=1,
        image_size=64,
        strict_sample=1,
    )
    grasps = [g for e in held["episodes"] for g in e["grasps"]]
    assert all(g["epsilon"] >= 0.0 and isinstance(g["sim"]["success"], bool) for g in grasps)
    assert sum(g["sim_strict"] is not None for g in grasps) == 1 == held["summary"]["strict_simulated"]
    assert held["summary"]["held_fraction"] == sum(not g["does_not_hold"] for g in grasps) / len(grasps)
    assert [x["failed"] for x in held["gates"]] == [False, False]
    with pytest.raises(hoiprior.InvalidInputError, match="gate"):
        hoiprior.qa(tmp_path / "local" / "prior", tmp_path / "qa3", fail_on=["nope>1"])
    with pytest.raises(hoiprior.InvalidInputError, match="executor"):
        hoiprior.run_job(job, executor="slurm")


def test_ray_executor_gives_the_local_dataset(tmp_path: Path, ray_cluster: str) -> None:
    local = hoiprior.run_job(demo_job(tmp_path, "local"))
    assert local["episodes_ok"] == 4
    # Through the CLI, as users run it: `hoi run JOB --executor ray --address ADDR`.
    hoi = os.environ.get("HOI", str(ROOT / "target" / "debug" / "hoi"))
    env = {**os.environ, "HOI_PYTHON": sys.executable, "RAY_USAGE_STATS_ENABLED": "0"}
    out = subprocess.run(
        [hoi, "run", str(demo_job(tmp_path, "ray")), "--executor", "ray", "--address", ray_cluster, "--workers", "2", "--json"],
        capture_output=True, text=True, env=env, timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    s = json.loads(out.stdout)
    assert s["executor"] == "ray" and s["episodes_ok"] == 4 and s["tasks_run"] == local["tasks_run"]
    a, b = files(tmp_path / "local" / "prior"), files(tmp_path / "ray" / "prior")
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], f"{k} differs between the local and the Ray executor"
    # The driver owns the catalog: a second Ray run does nothing.
    from hoiprior.ray_executor import run

    again = run(demo_job(tmp_path, "ray"), address=ray_cluster, workers=2)
    assert again["tasks_run"] == 0


def test_a_dead_ray_task_quarantines_its_episode() -> None:
    from hoiprior.ray_executor import _failed_result

    unit = {
        "episode": {"id": "e", "path": "/data/e.mcap", "hash": "h"},
        "tasks": [
            {"stage": "ingest", "run": False},
            {"stage": "transitions", "run": True},
            {"stage": "align", "run": True},
        ],
    }
    r = json.loads(_failed_result(json.dumps(unit), "WorkerCrashedError: killed"))
    assert r["episode"] == "e"
    assert [t["status"] for t in r["tasks"]] == ["skipped", "failed", "blocked"]
    assert "/data/e.mcap" in r["tasks"][1]["error"] and "WorkerCrashedError" in r["tasks"][1]["error"]
