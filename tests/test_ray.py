"""``hclt tune`` and ``hclt eval --engine ray`` on a real two-node Ray cluster on this
machine (a head and a worker node, one CPU each, started once for the module): a 3×3
grid whose best profile ``hclt eval --device`` reproduces, and evaluation result files
identical to ``--jobs 1`` although the worker node is killed part-way (its jobs are
retried on the head). The tune test runs first: the other one kills a node."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

SEQUENCES = "uav123_wakeboard7,uav123_person9,dtb70_Surfing06,Crossing"
TRACKERS = "kcf,hclt:vittrack"
RAY = Path(sys.executable).parent / "ray"


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, str]]]:
    """``(address, env)`` of a head and a worker node started with ``ray start``; Ray
    2.61 requires a token, made here in the tests' own home."""
    home = tmp_path_factory.mktemp("ray-home")
    env = {**os.environ, "HOME": str(home), "RAY_USAGE_STATS_ENABLED": "0"}
    subprocess.run([str(RAY), "get-auth-token", "--generate"], env=env, capture_output=True, check=True)
    env["RAY_AUTH_TOKEN_PATH"] = str(home / ".ray" / "auth_token")
    address = f"127.0.0.1:{_free_port()}"
    common = ["--num-cpus", "1", "--node-ip-address", "127.0.0.1", "--disable-usage-stats"]
    try:
        subprocess.run([str(RAY), "start", "--head", "--port", address.split(":")[1], "--include-dashboard",
                        "false", *common], env=env, capture_output=True, check=True, timeout=120)
        subprocess.run([str(RAY), "start", "--address", address, *common], env=env, capture_output=True,
                       check=True, timeout=120)
        yield address, env
    finally:
        subprocess.run([str(RAY), "stop", "--force"], env=env, capture_output=True, timeout=120)


def _eval(results: Path, data_root: Path, model_dir: Path, env: dict[str, str], *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hclt_cli", "eval", "--root", str(data_root), "--sequences",
                             SEQUENCES, "--trackers", TRACKERS, "--results", str(results), "--model-dir",
                             str(model_dir), "--no-plots", *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _result_files(results: Path) -> dict[str, bytes]:
    """Every file that holds boxes, records or a configuration (not the measured times)."""
    return {str(p.relative_to(results)): p.read_bytes() for p in sorted(results.rglob("*"))
            if p.is_file() and not p.name.endswith("_time.txt") and p.name != "report.json"}


def _worker_raylet() -> int:
    """The PID of the raylet started last: the worker node's."""
    raylets = []
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit()):
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            started = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
        except (OSError, IndexError, ValueError):
            continue
        if cmdline and cmdline[0].endswith(b"/raylet"):
            raylets.append((started, pid))
    assert len(raylets) >= 2, raylets
    return max(raylets)[1]


def test_tune_searches_a_grid_and_its_best_profile_reproduces_its_score(ray_cluster, tmp_path, data_root, model_dir):
    address, env = ray_cluster
    out = tmp_path / "tune"
    done = subprocess.run([sys.executable, "-m", "hclt_cli", "tune", "--root", str(data_root), "--sequences",
                           "uav123_wakeboard7", "--rd", "vittrack", "--grid", "switching.agree_iou=0.7,0.8,0.9",
                           "--grid", "max_fd_run=2,5,10", "--address", address, "--out", str(out), "--model-dir",
                           str(model_dir)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    trials = json.loads((out / "trials.json").read_text(), parse_constant=lambda c: pytest.fail(f"not strict: {c}"))
    points = {(t["params"]["switching.agree_iou"], t["params"]["switching.max_fd_run"]) for t in trials["trials"]}
    assert points == {(a, m) for a in (0.7, 0.8, 0.9) for m in (2, 5, 10)}
    assert len((out / "trials.csv").read_text().splitlines()) == 1 + 9
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    best = max(trials["trials"], key=lambda t: t["auc"])
    again = subprocess.run([sys.executable, "-m", "hclt_cli", "eval", "--root", str(data_root), "--sequences",
                            "uav123_wakeboard7", "--trackers", "hclt:vittrack", "--device",
                            str(out / "best.toml"), "--results", str(tmp_path / "eval"), "--no-plots",
                            "--model-dir", str(model_dir)], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    report = json.loads((tmp_path / "eval" / "otb" / "report.json").read_text())
    assert report["trackers"]["hclt:vittrack"]["sequence_mean"]["auc"] == pytest.approx(best["auc"], abs=1e-9)


def test_a_two_node_cluster_writes_what_one_process_writes_though_a_node_dies(
        ray_cluster, tmp_path, data_root, model_dir):
    address, env = ray_cluster
    local = _eval(tmp_path / "local", data_root, model_dir, env, "--jobs", "1")
    _, stderr = local.communicate(timeout=600)
    assert local.returncode == 0, stderr
    expected = _result_files(tmp_path / "local")
    # boxes per pair, records per hybrid sequence, a config and an (empty) lock per tracker
    assert len(expected) == 2 * 4 + 4 + 2 * 2

    # The worker node is killed once the first result is in, with both nodes still busy:
    # its job is retried on the head, and nothing it had done is lost or counted twice.
    cut = _eval(tmp_path / "cut", data_root, model_dir, env, "--engine", "ray", "--address", address)
    deadline = time.monotonic() + 300
    while not any((tmp_path / "cut").rglob("*.txt")) and time.monotonic() < deadline and cut.poll() is None:
        time.sleep(0.1)
    raylet = _worker_raylet()
    os.kill(raylet, signal.SIGKILL)
    _, stderr = cut.communicate(timeout=600)
    assert cut.returncode == 0, stderr
    assert not Path(f"/proc/{raylet}/cmdline").exists() or not Path(f"/proc/{raylet}/cmdline").read_bytes()
    assert _result_files(tmp_path / "cut") == expected


def test_a_cluster_that_is_not_there_is_one_line(tmp_path, data_root, model_dir):
    done = subprocess.run([sys.executable, "-m", "hclt_cli", "eval", "--root", str(data_root), "--sequences",
                           "Crossing", "--trackers", "kcf", "--results", str(tmp_path / "r"), "--model-dir",
                           str(model_dir), "--engine", "ray", "--address", f"127.0.0.1:{_free_port()}"],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "HOME": str(tmp_path), "RAY_USAGE_STATS_ENABLED": "0"})
    assert done.returncode != 0 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.strip().count("\n") == 0 and "Ray cluster" in done.stderr, done.stderr
