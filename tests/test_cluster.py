"""Campaigns and regression suites on a real Dask cluster: a `dask scheduler` and two `dask worker` processes on this
machine, as a user's cluster would be (not an in-process LocalCluster): a suite and a campaign through --dask, a
worker killed mid-campaign and every run still done (the scheduler reruns the dead worker's runs elsewhere)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shovelsim import cli
from shovelsim.paths import SCENARIOS

pytest.importorskip("distributed")
DASK = Path(sys.executable).parent / "dask"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(condition, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.2)


@pytest.fixture
def cluster(tmp_path):
    """A scheduler and two single-threaded workers, each a process of its own; yields (address, worker processes)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}  # a worker's tasks may start processes
    started = [subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                stdout=open(logs / "scheduler.log", "w"), stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)]
    from distributed import Client

    def workers_up(n):
        try:
            with Client(address, timeout="2s") as client:
                return len(client.scheduler_info()["workers"]) >= n
        except OSError:
            return False
    try:
        _wait_for(lambda: workers_up(0), 60.0)
        for k in range(2):
            started.append(subprocess.Popen([str(DASK), "worker", address, "--nthreads", "1", "--nworkers", "1",
                                             "--no-dashboard", "--name", f"w{k}", "--local-directory",
                                             str(tmp_path / f"w{k}")],
                                            stdout=open(logs / f"worker{k}.log", "w"), stderr=subprocess.STDOUT,
                                            env=env, start_new_session=True))
        _wait_for(lambda: workers_up(2), 60.0)
        yield address, started[1:]
    finally:
        for process in reversed(started):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process in started:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)


def test_a_suite_runs_on_a_dask_cluster_as_it_does_locally(cluster, tmp_path):
    address, _ = cluster
    code = cli.main(["-q", "regress", str(SCENARIOS / "suites" / "cycles.toml"), "--quick", "--dask", address,
                     "--out", str(tmp_path / "out")])
    assert code == cli.EXIT_OK
    report = json.loads((tmp_path / "out" / "regress.json").read_text())
    assert report["verdict"].startswith("PASSED") and len(report["times_s"]) == 3


CAMPAIGN = f"""[campaign]
name = "cluster"
scenario = "{SCENARIOS / 'truck-loading.toml'}"
runs = 6
seed = 3
passes_per_run = 1
[vary]
payload_kg = {{ min = 50000, max = 110000 }}
"""


def test_a_worker_killed_mid_campaign_costs_no_run(cluster, tmp_path):
    address, workers = cluster
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    out = tmp_path / "out"
    campaign = subprocess.Popen([sys.executable, "-m", "shovelsim.cli", "-q", "campaign", str(path), "--out", str(out),
                                 "--dask", address], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = out / "runs"
    _wait_for(lambda: runs.is_dir() and any((r / ".running").exists() for r in runs.iterdir()), 120.0)
    os.killpg(workers[0].pid, signal.SIGKILL)  # the worker and its nanny, mid-run
    _, err = campaign.communicate(timeout=600)
    assert campaign.returncode in (cli.EXIT_OK, cli.EXIT_BREACHED), err
    results = [json.loads((r / "result.json").read_text()) for r in runs.iterdir() if (r / "result.json").exists()]
    assert len(results) == 6 and all("passes" in r for r in results)
