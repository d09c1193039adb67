"""The sweep's Ray backend: every run a Ray task, on an existing cluster or a local instance.

Ray is an optional extra (`pip install 'samarl[ray]'`) and is imported here only. A task runs
`samarl.experiments.sweep.execute_run`, exactly what a local worker process runs, so the results
layout is the same; on a cluster every node needs samarl installed and the sweep directory on a
shared filesystem under the same path (RunSpec.run_dir is absolute). A task lost with its worker
or node is retried; it resumes from the run's last checkpoint.
"""

from __future__ import annotations

from types import ModuleType
from typing import Callable

from samarl.env.config import ConfigError
from samarl.experiments.sweep import RunOutcome, RunSpec, execute_run

RAY_MISSING = "the ray backend needs Ray, an optional extra: pip install 'samarl[ray]' (or pip install ray)"
TASK_RETRIES = 2  # for lost workers or nodes; a failing run reports its error instead of raising


def require_ray() -> ModuleType:
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray


def run_ray(specs: list[RunSpec], report: Callable[[RunOutcome], None], *, address: str | None, workers: int) -> None:
    """Submit every run; `report` gets each outcome as it finishes.

    `address`: the cluster to join (as `ray.init(address=...)` takes it, e.g. "auto" on a node of
    a cluster started with `ray start`); None starts a local instance of `workers` CPUs, unless
    this process is connected to Ray already, in which case that connection is used."""
    ray = require_ray()
    connected_here = not ray.is_initialized()
    if connected_here:
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False)
        else:
            ray.init(address=address)
    try:
        task = ray.remote(execute_run)
        pending = {}
        for spec in specs:
            # A local instance has `workers` CPUs; a task asking for more would never be scheduled.
            cpus = min(spec.cpus, workers) if address is None else spec.cpus
            pending[task.options(num_cpus=cpus, max_retries=TASK_RETRIES).remote(spec)] = spec
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                spec = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - the task's worker died: report it, go on
                    outcome = RunOutcome(
                        spec.name, "failed", 0.0, None, f"Ray task failed: {type(exc).__name__}: {exc}"
                    )
                report(outcome)
    finally:
        if connected_here:
            ray.shutdown()


__all__ = ["RAY_MISSING", "require_ray", "run_ray"]
