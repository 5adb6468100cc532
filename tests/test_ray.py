"""``hclt tune`` and ``hclt eval --engine ray`` on a real two-node Ray cluster on this
machine (a head and a worker node, one CPU each, on 127.0.0.1 only, started once for
the module): a 2×2 grid whose best profile ``hclt eval --device`` reproduces, searches
and evaluations stopped by a signal, and evaluation
result files identical to ``--jobs 1`` although the worker node is killed part-way (its
jobs are retried on the head). The test that kills a node runs last."""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hclt_process import hclt_here
from short_sequences import cut_root

pytestmark = pytest.mark.slow

SEQUENCES = "uav123_wakeboard7,uav123_person9,dtb70_Surfing06,Crossing"
FRAMES = 40
"""Of each sequence: what is tested is how jobs, trials and signals are handled, not the
sequences (uav123_person9's first 40 frames keep its absence, frames 17-28)."""
TRACKERS = "kcf,hclt:vittrack"
TRIALS = 40
"""Points of the stopped search's grid: far more than finish before the signal (a trial
takes a fraction of a second once Ray Tune has started)."""


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, str], int]]:
    """``(address, env, worker raylet's pid)`` of a head and a worker node on 127.0.0.1
    (``tests/ray_cluster.py``), with the token Ray 2.61 requires made in the tests' own
    home; both nodes must say they are on 127.0.0.1."""
    home = tmp_path_factory.mktemp("ray-home")
    env = {**os.environ, "HOME": str(home), "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "token"}
    cluster = subprocess.Popen([sys.executable, str(Path(__file__).with_name("ray_cluster.py"))], env=env,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert cluster.stdin is not None and cluster.stdout is not None
    try:
        address = cluster.stdout.readline().strip()
        nodes = [cluster.stdout.readline().strip() for _ in range(2)]
        assert address.startswith("127.0.0.1:") and nodes == ["127.0.0.1", "127.0.0.1"], (address, nodes)
        yield address, env, int(cluster.stdout.readline())
    finally:
        cluster.stdin.close()
        cluster.wait(timeout=120)


@pytest.fixture(scope="module")
def short_root(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """The four sequences, their first :data:`FRAMES` frames each (links to the shared ones)."""
    return cut_root(data_root, SEQUENCES.split(","), tmp_path_factory.mktemp("short"), FRAMES)


def _eval(results: Path, root: Path, model_dir: Path, env: dict[str, str], *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hclt_cli", "eval", "--root", str(root), "--sequences",
                             SEQUENCES, "--trackers", TRACKERS, "--results", str(results), "--model-dir",
                             str(model_dir), "--no-plots", *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _result_files(results: Path) -> dict[str, bytes]:
    """Every file that holds boxes, records or a configuration (not the measured times)."""
    return {str(p.relative_to(results)): p.read_bytes() for p in sorted(results.rglob("*"))
            if p.is_file() and not p.name.endswith("_time.txt") and p.name != "report.json"}


def test_tune_searches_a_grid_and_its_best_profile_reproduces_its_score(ray_cluster, tmp_path, short_root, model_dir):
    address, env, _ = ray_cluster
    out = tmp_path / "tune"
    done = subprocess.run([sys.executable, "-m", "hclt_cli", "tune", "--root", str(short_root), "--sequences",
                           "uav123_wakeboard7", "--rd", "vittrack", "--grid", "switching.agree_iou=0.7,0.9",
                           "--grid", "max_fd_run=2,10", "--address", address, "--out", str(out), "--model-dir",
                           str(model_dir)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    trials = json.loads((out / "trials.json").read_text(), parse_constant=lambda c: pytest.fail(f"not strict: {c}"))
    points = {(t["params"]["switching.agree_iou"], t["params"]["switching.max_fd_run"]) for t in trials["trials"]}
    assert points == {(a, m) for a in (0.7, 0.9) for m in (2, 10)}  # every pair of the two grids
    assert len((out / "trials.csv").read_text().splitlines()) == 1 + 4
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = max(trials["trials"], key=lambda t: t["auc"])
    again = hclt_here("eval", "--root", str(short_root), "--sequences", "uav123_wakeboard7", "--trackers",
                      "hclt:vittrack", "--device", str(out / "best.toml"), "--results", str(tmp_path / "eval"),
                      "--no-plots", "--model-dir", str(model_dir))
    assert again.returncode == 0, again.stderr
    report = json.loads((tmp_path / "eval" / "otb" / "report.json").read_text())
    assert report["trackers"]["hclt:vittrack"]["sequence_mean"]["auc"] == pytest.approx(best["auc"], abs=1e-9)


def _loopback(hex_address: str) -> bool:
    """Whether a ``/proc/net/tcp{,6}`` local address (``0100007F:1F90``) is on loopback."""
    raw = bytes.fromhex(hex_address.split(":")[0])
    host = ipaddress.ip_address(b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4)))
    mapped = getattr(host, "ipv4_mapped", None)
    return (mapped or host).is_loopback


def _listening(root: int) -> list[str]:
    """The local addresses of every TCP socket that ``root`` or a process below it
    listens on (``/proc/net/tcp`` and ``tcp6``, state 0A)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            with contextlib.suppress(OSError, IndexError):
                parents[int(entry)] = int(Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()[1])
    tree, grew = {root}, True
    while grew:
        below = {pid for pid, parent in parents.items() if parent in tree} - tree
        tree |= below
        grew = bool(below)
    sockets = set()
    for pid in tree:
        with contextlib.suppress(OSError):
            for fd in os.listdir(f"/proc/{pid}/fd"):
                with contextlib.suppress(OSError):
                    link = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if link.startswith("socket:["):
                        sockets.add(link[8:-1])
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in sockets:
                found.append(fields[1])
    return found


def test_ctrl_c_stops_a_search_and_writes_its_finished_trials(ray_cluster, tmp_path, data_root, model_dir):
    """Once the command says a trial is done: exit 130, every finished trial written (the
    unfinished ones raised KeyError), no traceback. SIGTERM takes the same way out (exit
    143); its native stack dump is the local instance's test below. The command's own
    line, not the trial's folder: Ray Tune syncs the folders late, and on a fast host
    only at the end, when every trial has finished. The whole sequence, not the short
    copy: on the copy a trial took well under a second."""
    address, env, _ = ray_cluster
    out = tmp_path / "tune"
    grid = ",".join(f"{0.50 + 0.01 * i:.2f}" for i in range(TRIALS))
    with (tmp_path / "stderr").open("w") as stderr_file:
        proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "tune", "--root", str(data_root), "--sequences",
                                 "uav123_wakeboard7", "--rd", "nanotrack-v2", "--grid", f"switching.agree_iou={grid}",
                                 "--address", address, "--out", str(out), "--model-dir", str(model_dir)], env=env,
                                stdout=subprocess.PIPE, stderr=stderr_file, text=True)
        assert proc.stdout is not None
        announced = next((line for line in proc.stdout if line.startswith("Ray:")), "")
        assert announced.startswith(f"Ray: the cluster at {address}, 2 nodes on 127.0.0.1,"), announced
        first = next((line for line in proc.stdout if line.startswith("trial ")), "")
        assert first.startswith(f"trial 1 of {TRIALS} done: objective "), first
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120)
    stderr = (tmp_path / "stderr").read_text()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "***" not in stderr, stderr
    # Every trial the command said was done is written; a trial that finished as the stop
    # landed is written too, though Ray Tune no longer called back to say so.
    said_done = [first, *(line for line in rest.splitlines() if line.startswith("trial "))]
    rows = (out / "trials.csv").read_text().splitlines()[1:]
    assert 1 <= len(said_done) <= len(rows) < TRIALS, (rows, said_done)
    settings = {f"{float(line.strip().rsplit('switching.agree_iou=', 1)[1].rstrip(')')):.2f}" for line in said_done}
    assert settings <= {f"{float(row.split(',')[0]):.2f}" for row in rows}, (rows, said_done)
    assert not list(out.rglob("*.pkl")) and not (out / "ray").exists()  # Ray Tune's bookkeeping is not left
    assert len(json.loads((out / "trials.json").read_text())["trials"]) == len(rows)
    assert (out / "best.toml").is_file()


def test_a_local_ray_instance_stays_on_loopback_and_sigterm_ends_the_evaluation(tmp_path, short_root, model_dir):
    """Ray's node and every socket it listens on are on 127.0.0.1; SIGTERM then ends the
    evaluation with 143 and one line, without Ray's SIGTERM exit (15) or its native stack
    dump, and what it kept is whole."""
    results = tmp_path / "results"
    env = {**os.environ, "HOME": str(tmp_path), "RAY_USAGE_STATS_ENABLED": "0"}
    with (tmp_path / "stderr").open("w") as stderr_file:
        proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "eval", "--root", str(short_root), "--sequences",
                                 SEQUENCES, "--trackers", TRACKERS, "--results", str(results), "--model-dir",
                                 str(model_dir), "--no-plots", "--engine", "ray", "--jobs", "1"], env=env,
                                stdout=subprocess.PIPE, stderr=stderr_file, text=True)
        assert proc.stdout is not None
        announced = next((line for line in proc.stdout if "Ray:" in line), "")
        assert "Ray: a local instance on 127.0.0.1, 1 CPUs" in announced, announced
        listening = _listening(proc.pid)
        assert listening and all(_loopback(a) for a in listening), listening
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
    stderr = (tmp_path / "stderr").read_text()
    assert proc.returncode == 143, stderr
    lines = stderr.strip().splitlines()
    assert lines[-1].startswith("hclt: error: terminated by SIGTERM"), stderr
    assert "Traceback" not in stderr and "***" not in stderr and "SIGTERM received" not in stderr, stderr
    for boxes in (p for p in results.rglob("*.txt") if not p.name.endswith("_time.txt")):
        assert (boxes.parent / f"{boxes.stem}_time.txt").is_file()


def test_a_two_node_cluster_writes_what_one_process_writes_though_a_node_dies(
        ray_cluster, tmp_path, short_root, model_dir):
    address, env, raylet = ray_cluster
    local = hclt_here("eval", "--root", str(short_root), "--sequences", SEQUENCES, "--trackers", TRACKERS,
                      "--results", str(tmp_path / "local"), "--model-dir", str(model_dir), "--no-plots", "--jobs", "1")
    assert local.returncode == 0, local.stderr
    expected = _result_files(tmp_path / "local")
    # boxes per pair, records per hybrid sequence, a config and an (empty) lock per tracker,
    # and the (empty) lock the reports are written under
    assert len(expected) == 2 * 4 + 4 + 2 * 2 + 1

    # The worker node is killed once the first result is in, with both nodes still busy:
    # its job is retried on the head, and nothing it had done is lost or counted twice.
    cut = _eval(tmp_path / "cut", short_root, model_dir, env, "--engine", "ray", "--address", address)
    deadline = time.monotonic() + 300
    while not any((tmp_path / "cut").rglob("*.txt")) and time.monotonic() < deadline and cut.poll() is None:
        time.sleep(0.1)
    os.kill(raylet, signal.SIGKILL)
    _, stderr = cut.communicate(timeout=600)
    assert cut.returncode == 0, stderr
    assert not Path(f"/proc/{raylet}/cmdline").exists() or not Path(f"/proc/{raylet}/cmdline").read_bytes()
    assert _result_files(tmp_path / "cut") == expected
