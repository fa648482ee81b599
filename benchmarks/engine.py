"""The sweep engine of every benchmark: seeded jobs run on Ray actors, results streamed back.

    rows = sweep("task_suite:run_one", jobs, workers=2, failed_row=make_failed_row,
                 on_row=print_progress, address=None)

Each job is a tuple of arguments of a module-level function named ``"module:function"`` (a
module of ``benchmarks/``, of the ``qpcastle`` package or of the standard library) that returns
the job's result row.  ``workers`` actors are started (one CPU each: ``ray.init(num_cpus=
workers)`` when this process starts Ray on this machine, or on an existing cluster at
``address``), each set up once: ``MUJOCO_GL=egl`` unless set, one torch, one OpenMP and one
Mesa (llvmpipe) thread, the repository as working directory, and an optional ``setup_ref``
function (e.g. one that loads the detector and the templates, called with ``setup_args``)
whose result the job function gets as the keyword ``state``.  Every actor runs one job at a
time; as each finishes (``ray.wait``) its row is handed to ``on_row`` and the actor gets the
next job, so results stream back in completion order.

A job whose function raises gives ``failed_row(job, reason, traceback)``; so does a job whose
actor died under it (killed, out of memory, a crash in native code): the actor is replaced and
the sweep goes on.  No job is dropped: ``sweep`` returns one row per job, in job order.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

__all__ = ["ROOT", "sweep"]

ROOT = Path(__file__).resolve().parent.parent
_BENCH = str(Path(__file__).resolve().parent)


def _resolve(ref: str) -> Callable:
    module, _, name = ref.partition(":")
    if _BENCH not in sys.path:
        sys.path.insert(0, _BENCH)
    return getattr(importlib.import_module(module), name)


def _setup_process() -> None:
    """One worker process: headless rendering, one thread for torch and OpenMP, the
    repository as working directory (configs are named relative to it)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.chdir(ROOT)
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # geometric-only installs
        pass


class _Worker:
    """One Ray actor: set up once, then one job per call."""

    def __init__(self, fn_ref: str, setup_ref: str | None, setup_args: tuple = ()):
        _setup_process()
        self.fn = _resolve(fn_ref)
        self.state = _resolve(setup_ref)(*setup_args) if setup_ref else None

    def pid(self) -> int:
        return os.getpid()

    def run(self, job: tuple):
        try:
            if self.state is None:
                return ("ok", self.fn(*job))
            return ("ok", self.fn(*job, state=self.state))
        except Exception as exc:  # noqa: BLE001 - recorded as a failed job
            return ("error", f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=6))


def _init_ray(workers: int, address: str | None):
    """Ray, started here with ``workers`` CPUs, or connected to the cluster at ``address``."""
    import ray

    if ray.is_initialized():
        return ray
    # the workers import this module and the job's: benchmarks/ and the repository on their
    # path (a local Ray's workers inherit this process's environment; on a cluster, every
    # node needs the repository at the same path)
    path = os.pathsep.join(p for p in (_BENCH, str(ROOT), os.environ.get("PYTHONPATH")) if p)
    # one thread each for OpenMP and Mesa's software renderer (llvmpipe starts one per core
    # in every worker otherwise: two workers on two cores then contend)
    env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}
    env["LP_NUM_THREADS"] = os.environ.get("LP_NUM_THREADS", "1")
    env["PYTHONPATH"] = path
    if address:
        ray.init(address=address, runtime_env={"env_vars": env}, log_to_driver=False)
    else:
        os.environ.update(env)
        ray.init(
            num_cpus=workers, include_dashboard=False, log_to_driver=False, logging_level="ERROR"
        )
    return ray


def sweep(
    fn_ref: str,
    jobs: Sequence[tuple],
    workers: int,
    failed_row: Callable[[tuple, str, str | None], dict],
    on_row: Callable[[tuple, object], None] | None = None,
    address: str | None = None,
    setup_ref: str | None = None,
    on_start: Callable[[list[int]], None] | None = None,
    setup_args: tuple = (),
) -> list:
    """Run ``fn_ref`` on every job (see the module docstring); the rows in job order (what
    the function returned, or the failed rows).  ``on_start``: called with the worker
    processes' ids once the actors are up.  ``setup_args``: the arguments of ``setup_ref``."""
    ray = _init_ray(workers, address)
    from ray.exceptions import RayActorError

    Actor = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Worker)
    actors = [Actor.remote(fn_ref, setup_ref, setup_args) for _ in range(min(workers, len(jobs)))]
    if on_start is not None:
        on_start(ray.get([a.pid.remote() for a in actors]))
    unset = object()
    rows: list = [unset] * len(jobs)
    todo = list(range(len(jobs)))[::-1]
    pending: dict = {}  # object ref -> (job index, actor)

    def submit(actor) -> None:
        if todo:
            i = todo.pop()
            pending[actor.run.remote(jobs[i])] = (i, actor)

    for a in actors:
        submit(a)
    try:
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            i, actor = pending.pop(done[0])
            try:
                out = ray.get(done[0])
                row = out[1] if out[0] == "ok" else failed_row(jobs[i], out[1], out[2])
            except RayActorError as exc:  # the worker process died under the job
                row = failed_row(jobs[i], f"worker died: {type(exc).__name__}", str(exc)[-2000:])
                actor = Actor.remote(fn_ref, setup_ref, setup_args)
                actors.append(actor)
            rows[i] = row
            if on_row is not None:
                on_row(jobs[i], row)
            submit(actor)
    finally:
        for a in actors:
            ray.kill(a)
    return [r for r in rows if r is not unset]
