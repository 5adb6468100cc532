"""``hclt eval --engine ray``: the evaluation's (tracker, sequence) jobs as Ray tasks, for
evaluations that outgrow one machine (``pip install 'hclt[ray]'``).

Each job is one task needing one CPU, which tracks on one thread as a ``--jobs`` worker
does. The workers only track: they send their boxes, scores, times and records back, and
the driver writes the result files, through the same code and cache rules as the local
pool. A worker that dies (its node lost, the process killed) has its task retried by Ray
on another worker, and since it wrote nothing, nothing partial is ever counted.
Progress comes back from the workers through a Ray queue; each job's frames count once
however often it is retried.

The workers read the sequences from the paths the driver found them at, so the dataset
root (and the model files) must be at the same path on every node: a network file
system, or the same checkout. A worker that cannot read them fails the evaluation with
one line that says so. Without ``--address`` a local Ray instance is started for the
evaluation (one worker per ``--jobs``) and stopped after it.
"""

from __future__ import annotations

import contextlib
import os
import queue
import socket
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from hclt_cli.errors import ClusterError, DatasetError, HcltError, InputError, first_line
from hclt_cli.eval.results import SequenceResult, write_result
from hclt_cli.eval.runner import PROGRESS_EVERY, EvalSetup, Job, ProgressFn, track_job
from hclt_cli.loop.record import FrameRecord

TASK_RETRIES = 3
"""Times a job is run again after its worker died (Ray's ``max_retries``)."""


def run_jobs_on_ray(jobs: list[Job], setup: EvalSetup, progress: ProgressFn, *, address: str | None,
                    workers: int) -> None:
    """Run ``jobs`` as Ray tasks on the cluster at ``address`` (or a local instance with
    ``workers`` CPUs), writing each result as it arrives."""
    with connect(address, workers) as ray:
        _run(ray, jobs, replace(setup, runtime=replace(setup.runtime, intra_op_threads=1, opencv_threads=1)),
             progress)


@contextlib.contextmanager
def connect(address: str | None, workers: int) -> Iterator[Any]:
    """The ``ray`` module, connected to the cluster at ``address`` or to a local instance
    of ``workers`` CPUs started here (and stopped on leaving)."""
    ray = _ray()
    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        try:
            ray.init(**options, log_to_driver=False, include_dashboard=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise InputError(f"cannot reach the Ray cluster at {address}: {first_line(err)}") from None
    try:
        yield ray
    finally:
        if started_here:
            ray.shutdown()


def _run(ray: Any, jobs: list[Job], setup: EvalSetup, progress: ProgressFn) -> None:
    from ray.util.queue import Queue
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    # The progress queue is an actor: kept on the driver's node, so that losing a worker
    # node loses none of it.
    here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)
    messages = Queue(actor_options={"num_cpus": 0, "scheduling_strategy": here})
    task = ray.remote(num_cpus=1, max_retries=TASK_RETRIES, retry_exceptions=False)(_track_on_worker)
    pending = {task.remote(job, setup, messages): job for job in jobs}
    counted = {(job.tracker, job.sequence.name): 0 for job in jobs}
    by_key = {(job.tracker, job.sequence.name): job for job in jobs}

    def drain() -> None:
        while True:
            try:
                key, done = messages.get_nowait()
            except queue.Empty:  # ray.util.queue.Empty subclasses it
                return
            if done > counted[key]:  # a retried job starts from 0 again: count only new frames
                progress(by_key[key], done - counted[key])
                counted[key] = done

    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            drain()
            for ref in ready:
                job = pending.pop(ref)
                try:
                    result, records = ray.get(ref)
                except ray.exceptions.RayTaskError as err:
                    if isinstance(err.cause, HcltError):
                        raise err.cause from None  # the worker's own one-line error
                    raise ClusterError(f"{job.tracker} on {job.sequence.name} failed on Ray: "
                                       f"{first_line(err.cause or err)}") from None
                except ray.exceptions.RayError as err:
                    raise ClusterError(f"{job.tracker} on {job.sequence.name} failed on Ray (finished jobs "
                                       f"are kept): {first_line(err)}") from None
                write_result(setup.results_dir, setup.dataset, job.tracker, job.sequence.name, result, records)
                key = (job.tracker, job.sequence.name)
                if counted[key] < len(job.sequence.frames):
                    progress(job, len(job.sequence.frames) - counted[key])
                    counted[key] = len(job.sequence.frames)
        drain()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        messages.shutdown()


def _track_on_worker(job: Job, setup: EvalSetup, messages: Any) -> tuple[SequenceResult, list[FrameRecord]]:
    """A Ray task: track one job and return what the driver writes."""
    missing = next((p for p in (job.sequence.frames[0], *_model_paths(setup)) if not Path(p).exists()), None)
    if missing is not None:
        raise DatasetError(f"Ray worker on {socket.gethostname()} cannot read {missing}: the dataset root and "
                           "the models must be at the same path on every node (a shared file system)")
    key = (job.tracker, job.sequence.name)
    done = 0

    def report(n: int) -> None:
        nonlocal done
        done += n
        if done % PROGRESS_EVERY == 0 or done == len(job.sequence.frames):
            messages.put_nowait((key, done))

    return track_job(job, setup, report)


def _model_paths(setup: EvalSetup) -> list[Path]:
    model_dir = setup.builder.model_dir
    return [model_dir] if model_dir is not None else []


def _ray() -> Any:
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report home from an evaluation
    try:
        import ray
    except ImportError:
        raise InputError("--engine ray needs Ray: pip install 'hclt[ray]'") from None
    return ray

