"""`bee-sim evaluate --backend ray` on a real cluster of two Ray nodes, each started as its own
`ray start` process (as on two machines), against the local pool: the same records and the
same tables."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from bee_sim.cli import main as bee_sim_main

ray = pytest.importorskip("ray", reason="the ray extra is not installed")

EXPERIMENT = """
name: tiny_ray
out: {out}
env: {{config: tiny}}
models: [random, greedy]
horizons: [20, 30, 40]
scenarios: 2
runs: 2
seed: 1000000
milp: {{solver: cbc, time_limit: 20, gap: 0.0}}
figures: [pollen]
recordings: []
workers: 2
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray(*args: str) -> list[str]:
    return [str(Path(sys.executable).with_name("ray")), *args]


@pytest.fixture
def cluster():
    """A head and a second node, one CPU each, in processes of their own (`--block`), stopped
    here: `ray stop` would stop every Ray process on the machine."""
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # Ray's socket paths must stay short
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    procs = [subprocess.Popen(_ray("start", "--head", "--block", f"--port={port}",
                                   "--num-cpus=1", "--include-dashboard=false",
                                   f"--temp-dir={temp}", "--disable-usage-stats"),
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True, start_new_session=True)]
    address = f"127.0.0.1:{port}"
    try:
        _wait_for_nodes(address, 1, procs)
        procs.append(subprocess.Popen(_ray("start", "--block", f"--address={address}",
                                           "--num-cpus=1", "--disable-usage-stats"),
                                      env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True,
                                      start_new_session=True))
        _wait_for_nodes(address, 2, procs)
        yield address
    finally:
        # the second node first, and SIGTERM to `ray start` alone: it drains through the
        # head's GCS, which a signal to the whole group would stop first (then the drain
        # waits 30 s for it); whatever is left of the group goes after
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)


def _wait_for_nodes(address: str, n: int, procs: list[subprocess.Popen]) -> None:
    """Until the head's port takes connections and the cluster counts `n` live nodes."""
    host, port = address.split(":")
    script = ("import ray,sys; ray.init(address=sys.argv[1], log_to_driver=False); "
              "print(sum(x['Alive'] for x in ray.nodes()))")
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        for p in procs:
            assert p.poll() is None, f"a Ray node exited: {p.stderr.read()[-2000:]}"
        try:
            socket.create_connection((host, int(port)), timeout=1).close()
            out = subprocess.run([sys.executable, "-c", script, address], capture_output=True,
                                 text=True, timeout=30, check=False)
        except (OSError, subprocess.TimeoutExpired):
            time.sleep(1)
            continue
        if out.returncode == 0 and out.stdout.strip().splitlines()[-1:] == [str(n)]:
            return
        time.sleep(1)
    pytest.fail(f"the Ray cluster at {address} did not reach {n} nodes in 90 s")


def test_the_study_on_two_ray_nodes_equals_the_local_pool(tmp_path, cluster, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the workers run from the driver's folder (same workspace)
    local, remote = tmp_path / "local", tmp_path / "ray"
    (tmp_path / "exp.yaml").write_text(EXPERIMENT.format(out=local))
    assert bee_sim_main(["evaluate", "--config", "exp.yaml", "--quiet"]) == 0
    assert bee_sim_main(["evaluate", "--config", "exp.yaml", "--quiet", "--out", str(remote),
                         "--backend", "ray", "--address", cluster]) == 0

    meta = json.loads((remote / "study.json").read_text())
    assert meta["backend"] == "ray" and meta["cells_run"] == 6
    assert len(meta["nodes"]) == 2, f"every cell ran on one node: {meta['nodes']}"
    tables = sorted(p.name for p in local.iterdir() if p.suffix in (".md", ".csv"))
    assert "table6.md" in tables and "table8.csv" in tables
    for name in tables:  # byte for byte; only the report says how long the run took
        if name != "report.md":
            assert (remote / name).read_bytes() == (local / name).read_bytes(), name
    for cell in (local / "cells").glob("*.json"):
        assert json.loads((remote / "cells" / cell.name).read_text())["records"] == \
            json.loads(cell.read_text())["records"], cell.name

    # the cache is the local one's: a rerun on the cluster runs nothing
    assert bee_sim_main(["evaluate", "--config", "exp.yaml", "--quiet", "--out", str(remote),
                         "--backend", "ray", "--address", cluster]) == 0
    assert json.loads((remote / "study.json").read_text())["cells_cached"] == 6


def test_no_cluster_at_the_address_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exp.yaml").write_text(EXPERIMENT.format(out=tmp_path / "out"))
    code = bee_sim_main(["evaluate", "--config", "exp.yaml", "--quiet", "--backend", "ray",
                         "--address", f"127.0.0.1:{_free_port()}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no Ray cluster at 127.0.0.1:" in err[0], err
