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
evaluation (one worker per ``--jobs``) on 127.0.0.1 only, and stopped after it.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import queue
import signal
import socket
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from hclt_cli.errors import ClusterError, DatasetError, HcltError, InputError, first_line
from hclt_cli.eval.results import SequenceResult, write_result
from hclt_cli.eval.runner import PROGRESS_EVERY, EvalSetup, Job, ProgressFn, track_job
from hclt_cli.hosts import LOOPBACK, is_loopback
from hclt_cli.loop.record import FrameRecord

TASK_RETRIES = 3
"""Times a job is run again after its worker died (Ray's ``max_retries``)."""
PROBE_TIMEOUT_S = 10.0
"""How long a cluster's address may take to accept a connection before hclt gives up."""
RAY_MISSING = "--engine ray and hclt tune need Ray: pip install 'hclt[ray]'"


def run_jobs_on_ray(jobs: list[Job], setup: EvalSetup, progress: ProgressFn, *, address: str | None,
                    workers: int, announce: Callable[[str], None] = lambda _line: None) -> None:
    """Run ``jobs`` as Ray tasks on the cluster at ``address`` (or a local instance with
    ``workers`` CPUs), writing each result as it arrives; ``announce`` gets one line
    saying where they run."""
    worker_setup = replace(setup, runtime=replace(setup.runtime, intra_op_threads=1, opencv_threads=1))
    with signals_between_calls() as raise_pending_signal, connect(address, workers, announce) as ray:
        _run(ray, jobs, worker_setup, progress, raise_pending_signal)


@contextlib.contextmanager
def connect(address: str | None, workers: int,
            announce: Callable[[str], None] = lambda _line: None) -> Iterator[Any]:
    """The ``ray`` module, connected to the cluster at ``address`` or to a local instance
    of ``workers`` CPUs started here (and stopped on leaving); ``announce`` gets one line
    saying which, with the addresses Ray registered the nodes on.

    A local instance binds to and registers on 127.0.0.1 only, and so does the driver of
    a cluster at a loopback address: Ray on Linux otherwise registers a node on the
    host's network address, and rewrites a loopback ``--address`` to it. A user who
    wants a cluster on the network names its address. ``address`` is probed first
    (:func:`probe`), so a cluster that is not there is one line after a bounded wait,
    not a connection Ray retries for minutes. SIGTERM keeps the handler it had before
    Ray starts: Ray's driver replaces it with one that exits with status 15 and with a
    native one that prints a stack dump.
    """
    if address is not None:
        probe(address)
    ray = _ray(loopback=address is None or is_loopback(split_address(address)[0]))
    started_here = not ray.is_initialized()
    if started_here:
        # "local": a new instance, not the cluster Ray last started on this machine (its default)
        options: dict[str, Any] = ({"address": address} if address else
                                   {"address": "local", "num_cpus": workers, "_node_ip_address": LOOPBACK})
        with _sigterm_kept():
            try:
                ray.init(**options, log_to_driver=False, include_dashboard=False, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError, ray.exceptions.RayError) as err:
                where = f"reach the Ray cluster at {address}" if address else "start a local Ray instance"
                raise ClusterError(f"cannot {where}: {first_line(err)}") from None
    try:
        if started_here and address is None and not is_loopback(node_address(ray)):
            raise ClusterError(f"the local Ray instance registered on {node_address(ray)}, not on {LOOPBACK} "
                               "(Ray was imported before hclt could keep it on loopback)")
        announce(describe(ray, address))
        yield ray
    finally:
        if started_here:
            ray.shutdown()


def describe(ray: Any, address: str | None) -> str:
    """``Ray: a local instance on 127.0.0.1, 2 CPUs``, or the cluster at ``address`` with
    the addresses of its nodes."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    hosts = ", ".join(sorted({str(n["NodeManagerAddress"]) for n in nodes}))
    cpus = int(sum(n.get("Resources", {}).get("CPU", 0) for n in nodes))
    if address is None:
        return f"Ray: a local instance on {hosts}, {cpus} CPUs"
    return f"Ray: the cluster at {address}, {len(nodes)} nodes on {hosts}, {cpus} CPUs"


def node_address(ray: Any) -> str:
    """The address Ray registered this machine's node on."""
    return str(ray.util.get_node_ip_address())


def split_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` or ``[IPv6]:PORT`` → (host, port); anything else is an
    :class:`InputError`."""
    host, sep, port_text = address.strip().rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise InputError(f"--address expects HOST:PORT with a port in 1..65535 (a Ray cluster's head), "
                         f"got {address!r}")
    return host, int(port_text)


def probe(address: str) -> None:
    """A :class:`ClusterError` unless something accepts connections at ``address``
    within :data:`PROBE_TIMEOUT_S`: a refused port or an unknown host fails at once."""
    host, port = split_address(address)
    try:
        with socket.create_connection((host, port), timeout=PROBE_TIMEOUT_S):
            pass
    except socket.gaierror as err:
        raise ClusterError(f"cannot reach the Ray cluster at {address}: unknown host ({err.strerror})") from None
    except TimeoutError:
        raise ClusterError(f"cannot reach the Ray cluster at {address}: no answer within "
                           f"{PROBE_TIMEOUT_S:g} s") from None
    except OSError as err:
        raise ClusterError(f"cannot reach the Ray cluster at {address}: "
                           f"{(err.strerror or str(err)).lower()}") from None


@contextlib.contextmanager
def _sigterm_kept() -> Iterator[None]:
    """Put SIGTERM's handler back as it was before the block (see :func:`connect`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGTERM)
    try:
        yield
    finally:
        # set again even if Python thinks it is in place: Ray's native handler replaced it
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def _run(ray: Any, jobs: list[Job], setup: EvalSetup, progress: ProgressFn,
         raise_pending_signal: Callable[[], None]) -> None:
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
            raise_pending_signal()
        drain()
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        messages.shutdown()


@contextlib.contextmanager
def signals_between_calls() -> Iterator[Callable[[], None]]:
    """Hold SIGINT and SIGTERM back during the block, and yield the function that then
    runs the handlers they would have run (raising ``KeyboardInterrupt`` or
    :class:`~hclt_cli.errors.Terminated`).

    An exception raised by a signal handler while Ray's native code waits comes out as
    ``SystemError: ... returned a result with an exception set`` with a traceback; raised
    between Ray's calls, it ends the run as the handler meant."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    arrived: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous: dict[int, Any] = {signum: signal.signal(signum, lambda signum, _frame: arrived.append(signum))
                                for signum in held}

    def run_handlers() -> None:
        for signum in arrived:
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                raise SystemExit(128 + signum)
        arrived.clear()

    try:
        yield run_handlers
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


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


def require_ray() -> None:
    """An :class:`InputError` now, before any work, where Ray is not installed."""
    if importlib.util.find_spec("ray") is None:
        raise InputError(RAY_MISSING)


def _ray(*, loopback: bool) -> Any:
    """The ``ray`` module; with ``loopback``, imported so that this machine's node is
    127.0.0.1: Ray reads that from ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` once, when it is
    first imported (off, it takes the loopback address as the node's, as on a laptop)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report home from an evaluation
    if loopback and "ray" not in sys.modules:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    try:
        import ray
    except ImportError:
        raise InputError(RAY_MISSING) from None
    return ray

