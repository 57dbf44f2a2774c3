"""The study's cells on a Ray cluster (`bee-sim evaluate --backend ray [--address HOST:PORT]`).

Each cell is one Ray task of one CPU; the driver (this process) keeps the cache and the
progress exactly as the local pool does, so the records, the cache and the results are the
same wherever a cell ran. A worker needs the same workspace at the same path as the driver
(the configs, the checkpoints and bee_sim itself, importable by the Python that ran
`ray start`): docs/deploy.md, "The study on a Ray cluster". `ray` is an optional extra
(`bee_sim[ray]`), imported only here.
"""

from __future__ import annotations

import os
import socket
import time
from collections import Counter
from collections.abc import Callable

from .cells import Cell, run_cell
from .spec import Experiment


class RayError(ValueError):
    """No ray package, or no cluster at the address: one line for the command line."""


def _on_worker(exp: Experiment, cell: Cell, cwd: str) -> tuple[list[dict], float, str]:
    """One cell, from the driver's folder (the experiment's paths are relative to it)."""
    os.chdir(cwd)
    s0 = time.perf_counter()
    records = run_cell(exp, cell)
    return records, time.perf_counter() - s0, socket.gethostname() + ":" + _node_id()


def _node_id() -> str:
    import ray
    return ray.get_runtime_context().get_node_id()[:8]


def _check_reachable(address: str | None, timeout: float = 5.0) -> None:
    """A HOST:PORT address must take a connection (a head's GCS port), else one line."""
    if not address or address == "auto" or "://" in address:
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise RayError(f"--address: expected HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise RayError(f"--backend ray: no Ray cluster at {address}: "
                             f"{exc.strerror or exc}") from None


def run_on_ray(exp: Experiment, todo: list[Cell], address: str | None,
               finish: Callable[[Cell, list[dict], float], None]) -> tuple[int, Counter]:
    """Run `todo` on the cluster at `address` (None: Ray's own default, RAY_ADDRESS or a new
    local one), calling `finish` as each cell comes back. Returns the cluster's CPUs and how
    many cells each node ran."""
    try:
        import ray
    except ImportError:
        raise RayError("--backend ray needs the ray package (pip install "
                             "'bee_sim[ray]', or the workspace's requirements.txt)") from None
    _check_reachable(address)  # ray.init retries an address with nothing on it for minutes
    try:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RayError(f"--backend ray: no Ray cluster at {address or 'the default'}: "
                             f"{first}") from None
    nodes: Counter = Counter()
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        # SPREAD: a sweep wants every node busy; the default packs the driver's node first,
        # and left a second node idle when its resources were reported late
        task = ray.remote(num_cpus=1, max_retries=0, scheduling_strategy="SPREAD")(_on_worker)
        refs = {task.remote(exp, c, os.getcwd()): c for c in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                records, seconds, node = ray.get(ref)
                nodes[node] += 1
                finish(refs[ref], records, seconds)
    finally:
        ray.shutdown()
    return cpus, nodes
