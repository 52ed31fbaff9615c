"""The Ray executor of the job runner: the same tasks as the local executor, as Ray tasks.

The driver (this process) owns the run catalog through :class:`hoiprior._native.JobDriver`;
each Ray task executes one episode's stale tasks with :func:`hoiprior._native.execute_unit`
against the job's artifact store, which every node must reach at the same path (a shared
filesystem on a cluster). Ray does the scheduling; hoiprior adds no scheduler of its own.

Command line (what ``hoi run JOB --executor ray`` calls)::

    python -m hoiprior.ray_executor JOB.toml [--address ADDR] [--workers N] [--failed] [--json]

Exit codes are ``hoi run``'s: 0 all episodes ok, 3 some quarantined, 2 a fatal error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Iterator
from typing import Any

from . import _native

EXIT_OK, EXIT_FATAL, EXIT_QUARANTINED = 0, 2, 3


def _execute(spec_json: str, unit_json: str) -> str:
    # Imported inside the task so workers import the extension module themselves.
    from hoiprior import _native as native

    return native.execute_unit(spec_json, unit_json)


def _failed_result(unit_json: str, error: str) -> str:
    """The result of a unit whose Ray task died (worker crash, out of memory): its first task to
    run failed with the error, the ones after it blocked, the rest skipped."""
    unit = json.loads(unit_json)
    tasks, failed = [], False
    for t in unit["tasks"]:
        if failed:
            status, err = "blocked", "not run: the Ray task failed"
        elif t["run"]:
            status, err, failed = "failed", f"{unit['episode']['path']}: Ray task failed: {error}", True
        else:
            status, err = "skipped", None
        tasks.append({"stage": t["stage"], "status": status, "seconds": 0.0, "error": err, "warnings": [], "bytes": 0})
    return json.dumps({"episode": unit["episode"]["id"], "tasks": tasks})


def run(
    job: str | os.PathLike[str],
    *,
    address: str | None = None,
    workers: int = 0,
    failed: bool = False,
    progress: bool = False,
) -> dict[str, Any]:
    """Run ``job`` with its tasks as Ray tasks; returns the run summary (``hoi run --json``'s).

    ``address``: a running Ray cluster (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:10001"``);
    ``None`` starts a local Ray with ``workers`` CPUs (0: all cores). ``workers`` also bounds
    the tasks in flight. ``failed``: only the episodes that failed last time.
    """
    import ray

    driver = _native.JobDriver(os.fspath(job), failed=failed, executor="ray", workers=workers, progress=progress)
    units: list[str] = driver.pending()
    started_here = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=workers or None, **kwargs)
        started_here = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        in_flight = max(1, min(workers or cpus, cpus))
        spec_ref = ray.put(driver.spec_json)
        task = ray.remote(num_cpus=1, max_retries=1)(_execute)
        pending: dict[Any, str] = {}
        queue: Iterator[str] = iter(units)

        def submit() -> None:
            for u in queue:
                pending[task.remote(spec_ref, u)] = u
                if len(pending) >= in_flight:
                    return

        submit()
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                unit = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as e:  # a dead worker or task: the episode is quarantined
                    result = _failed_result(unit, f"{type(e).__name__}: {e}")
                driver.record(result)
            submit()
        return dict(json.loads(driver.finish()))
    finally:
        if started_here:
            ray.shutdown()


def _print(s: dict[str, Any]) -> None:
    print(
        f"run {s['run_id']} of job {s['job']} (ray executor, {s['workers']} workers): {s['episodes']} episodes, "
        f"{s['episodes_ok']} ok, {s['episodes_failed']} quarantined; tasks run {s['tasks_run']}, "
        f"skipped {s['tasks_skipped']}, failed {s['tasks_failed']}, blocked {s['tasks_blocked']} in {s['seconds']:.1f} s"
    )
    for q in s["quarantined"]:
        print(f"quarantined {q['episode']} (stage {q['stage']}): {q['error']}")
    print(f"dataset: {s['dataset']}   store: {s['store']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hoiprior.ray_executor", description=__doc__.split("\n")[0])
    p.add_argument("job", help="the job file (TOML)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--workers", type=int, default=0, help="tasks in flight / local Ray CPUs (0 = all cores)")
    p.add_argument("--failed", action="store_true", help="only the episodes that failed last time")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    a = p.parse_args(argv)
    try:
        s = run(a.job, address=a.address, workers=a.workers, failed=a.failed, progress=not a.json and sys.stderr.isatty())
    except ImportError as e:
        print(f"error: the Ray executor needs the `ray` package ({e}); pip install 'ray>=2.40'", file=sys.stderr)
        return EXIT_FATAL
    except _native.HoipriorError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_FATAL
    if a.json:
        print(json.dumps(s, indent=2))
    else:
        _print(s)
    return EXIT_QUARANTINED if s["episodes_failed"] else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
