"""A Dask cluster of separate processes on loopback: ``dask scheduler`` and ``dask worker``
commands, as a lab's cluster runs, not a ``LocalCluster`` inside this process.

Used by the tests and ``replay bench`` to check that a sweep sent to a running scheduler
(``--scheduler ADDRESS``) writes the same bytes as a serial one.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path


def _dask_command() -> list[str]:
    """The ``dask`` command of this interpreter's environment (its console script, else ``-m``)."""
    script = Path(sys.executable).with_name("dask")
    if script.is_file():
        return [str(script)]
    found = shutil.which("dask")
    return [found] if found else [sys.executable, "-m", "distributed.cli.dask_scheduler"]


@contextlib.contextmanager
def process_cluster(workers: int = 2, timeout_s: float = 60.0) -> Iterator[str]:
    """Start a scheduler and ``workers`` single-thread worker processes on 127.0.0.1 (any free
    ports, no dashboards); yield the scheduler's address; stop them all on exit."""
    from distributed import Client

    dask = _dask_command()
    with tempfile.TemporaryDirectory(prefix="replay-cluster-") as tmp:
        file = Path(tmp) / "scheduler.json"
        env = {**os.environ, "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
        procs = [
            subprocess.Popen(
                [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                 "--scheduler-file", str(file)],
                **quiet,
            )
        ]  # fmt: skip
        try:
            deadline = time.monotonic() + timeout_s
            while not file.is_file() or not file.read_text().strip():
                if time.monotonic() > deadline or procs[0].poll() is not None:
                    raise RuntimeError("dask scheduler did not start")
                time.sleep(0.1)
            address = json.loads(file.read_text())["address"]
            for _ in range(workers):
                procs.append(
                    subprocess.Popen(
                        [*dask, "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                         "--host", "127.0.0.1"],
                        **quiet,
                    )
                )  # fmt: skip
            with Client(address, timeout=timeout_s) as client:
                client.wait_for_workers(workers, timeout=timeout_s)
            yield address
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
