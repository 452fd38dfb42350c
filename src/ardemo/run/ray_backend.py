"""The Ray executor: items become Ray tasks on a cluster (joined) or on a Ray started here.

``RayExecutor.start_local(num_cpus)`` starts a Ray head in this process for the job: its files go
to a fresh temporary folder (removed at close), it takes 127.0.0.1 as its node address
(:data:`LOOPBACK_ENV`), has no dashboard, sends
no usage statistics and uses no auth token (``RAY_AUTH_MODE=disabled``; otherwise Ray writes a
token under the home folder). Ray still listens on every interface even when told 127.0.0.1, so
only connect to it through loopback. ``close()`` shuts it down and then makes sure that every
process it started (``gcs_server``, ``raylet``, workers, agents) is gone, by PID: a plain shutdown
can leave ``gcs_server`` and ``raylet`` behind.

``RayExecutor.join(address)`` connects to a running cluster (``host:port`` of its GCS, or
``auto``); ``close()`` then only disconnects. The cluster's nodes need ardemo installed.

Ray is an optional extra (``pip install 'ardemo[ray]'``); it is imported only here.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import sys
import tempfile
import time
from typing import Any

from .base import Executor
from .errors import RunError
from .outcome import Lost, _Done, call_item

RAY_ENV = {"RAY_AUTH_MODE": "disabled", "RAY_USAGE_STATS_ENABLED": "0", "RAY_DISABLE_IMPORT_WARNING": "1"}
"""Set before Ray is imported: no token in the home folder, no usage reports."""

_ANSI = re.compile(r"\x1b\[[0-9;]*m")

START_ATTEMPTS = 2
"""Tries to start a local Ray: Ray gives its raylet a fixed 30 s to register, which an overloaded
machine can miss once."""

OBJECT_STORE_BYTES = 200 * 1024**2
"""Object store of a local Ray: the jobs pass small items and results, not arrays."""


LOCAL_ENV = {"RAY_worker_niceness": "0"}
"""Set before a local Ray starts: its workers run at the priority of the process that started
the job, like local worker processes (Ray's default renices workers to 15, which on a busy
machine hands their CPU to everything else)."""


LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
"""Makes Ray take 127.0.0.1 as this node's address (its single-machine mode; by default it
replaces 127.0.0.1 with the machine's network address). Set for a local Ray and for joining one
through a loopback address, before Ray is imported; Ray's processes inherit it."""


def _is_loopback(address: str) -> bool:
    host = address.rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def _import_ray(loopback: bool) -> Any:
    for k, v in {**RAY_ENV, **(LOOPBACK_ENV if loopback else {})}.items():
        os.environ.setdefault(k, v)
    try:
        import ray
        from ray._private import ray_constants
    except ImportError:
        raise RunError("Ray is not installed; install it with: pip install 'ardemo[ray]' (ray==2.60.0)") from None
    if loopback:  # read from the environment when Ray was imported, which may have been before us
        ray_constants.ENABLE_RAY_CLUSTER = False
    return ray


def _descendants(pid: int) -> dict[int, int]:
    """pid -> start time (clock ticks) of every living descendant of ``pid`` (from /proc)."""
    parent: dict[int, int] = {}
    start: dict[int, int] = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                stat = f.read().decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2 :].split()
        parent[int(name)] = int(fields[1])
        start[int(name)] = int(fields[19])
    out: dict[int, int] = {}
    frontier = [pid]
    while frontier:
        p = frontier.pop()
        for child, ppid in parent.items():
            if ppid == p and child not in out:
                out[child] = start[child]
                frontier.append(child)
    return out


def _same_process(pid: int, start_ticks: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode(errors="replace")
    except OSError:
        return False
    fields = stat[stat.rfind(")") + 2 :].split()
    return int(fields[19]) == start_ticks and fields[0] != "Z"


def _probe(address: str, timeout_s: float = 3.0) -> None:
    """Fail in one sentence, within ``timeout_s``, when nothing listens at ``host:port`` (Ray
    itself retries for minutes)."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise RunError(f"--ray needs 'local' or a cluster address host:port, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise RunError(f"could not join the Ray cluster at {address}: nothing answers there ({e.strerror or e})") from None


def _job_config(ray: Any) -> Any:
    """Workers search the driver's import path too (on this machine these are the same folders),
    so a job function from a script or a test module unpickles in them as it does locally."""
    paths = [p for p in dict.fromkeys(os.path.abspath(p or os.curdir) for p in sys.path) if os.path.isdir(p)]
    return ray.job_config.JobConfig(_py_driver_sys_path=paths)


def _task(fn: Any, item: Any) -> _Done:
    return call_item(fn, item)


class RayExecutor(Executor):
    """Items as Ray tasks (one CPU each, no retries: a failure is reported, not repeated)."""

    kind = "ray"

    def __init__(self, ray: Any, workers: int, address: str, owned: bool, temp_dir: str | None, tree: dict[int, int]) -> None:
        super().__init__(workers)
        self._ray = ray
        self.address = address
        """The GCS address of the cluster (``host:port``); another driver joins with it."""
        self.owned = owned
        """This executor started the Ray it uses (and stops it at close)."""
        self._temp_dir = temp_dir
        self._tree = tree
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_task)
        x = ray.exceptions
        self._lost_errors = tuple(
            getattr(x, n) for n in ("WorkerCrashedError", "NodeDiedError", "ObjectLostError", "OwnerDiedError", "LocalRayletDiedError") if hasattr(x, n)
        )

    # ---------------------------------------------------------------- starting

    @classmethod
    def start_local(cls, num_cpus: int) -> RayExecutor:
        """Start a Ray head here with ``num_cpus`` CPUs (see the module docstring)."""
        if num_cpus < 1:
            raise RunError(f"a local Ray needs at least one CPU, got {num_cpus}")
        ray = _import_ray(loopback=True)
        if ray.is_initialized():
            raise RunError("Ray is already initialized in this process; close the other executor first")
        for k, v in LOCAL_ENV.items():
            os.environ.setdefault(k, v)
        for attempt in range(START_ATTEMPTS):
            temp_dir = tempfile.mkdtemp(prefix="ardemo-ray-")
            before = set(_descendants(os.getpid()))
            try:
                info = ray.init(
                    num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1", _temp_dir=temp_dir,
                    object_store_memory=OBJECT_STORE_BYTES, log_to_driver=False, logging_level="WARNING", namespace="ardemo", job_config=_job_config(ray),
                )
                break
            except Exception as e:  # noqa: BLE001 - any start failure is one sentence
                if ray.is_initialized():
                    ray.shutdown()
                _stop_tree({p: s for p, s in _descendants(os.getpid()).items() if p not in before})
                shutil.rmtree(temp_dir, ignore_errors=True)
                if attempt + 1 == START_ATTEMPTS:
                    raise RunError(f"could not start a local Ray: {e}") from None
        tree = {p: s for p, s in _descendants(os.getpid()).items() if p not in before}
        address = str(info.address_info.get("gcs_address") or info.address_info.get("address"))
        return cls(ray, num_cpus, address, True, temp_dir, tree)

    @classmethod
    def join(cls, address: str) -> RayExecutor:
        """Connect to the running Ray cluster at ``address`` (``host:port`` or ``auto``)."""
        ray = _import_ray(loopback=_is_loopback(address))
        if ray.is_initialized():
            raise RunError("Ray is already initialized in this process; close the other executor first")
        if address != "auto":
            _probe(address)
        try:
            ray.init(address=address, log_to_driver=False, logging_level="WARNING", namespace="ardemo", job_config=_job_config(ray))
        except Exception as e:  # noqa: BLE001
            raise RunError(f"could not join the Ray cluster at {address}: {str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__}") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        return cls(ray, max(1, cpus), address, False, None, {})

    def describe(self) -> str:
        where = "on a local Ray" if self.owned else "on the Ray cluster"
        return f"{where} at {self.address} ({self.workers} CPUs)"

    # ---------------------------------------------------------------- backend

    def _prepare(self, fn: Any) -> Any:
        return self._ray.put(fn)

    def _submit(self, fn: Any, item: Any) -> Any:
        return self._remote.remote(fn, item)

    def _wait(self, handles: list[Any]) -> list[tuple[Any, _Done | str]]:
        ready, _ = self._ray.wait(handles, num_returns=1)
        out: list[tuple[Any, _Done | str]] = []
        for ref in ready:
            try:
                out.append((ref, self._ray.get(ref)))
            except self._lost_errors as e:  # a dead worker or node: the item may be innocent
                out.append((ref, Lost(f"Ray lost this item twice ({type(e).__name__})")))
            except Exception as e:  # noqa: BLE001 - e.g. the item or function did not unpickle there
                cause = getattr(e, "cause", None) or e
                cause = getattr(cause, "cause", None) or cause
                first = _ANSI.sub("", str(cause)).strip().splitlines()
                out.append((ref, f"Ray could not run this item: {type(cause).__name__}{': ' + first[0] if first else ''}"))
        return out

    def _cancel(self, handles: list[Any]) -> None:
        for ref in handles:
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass

    # ---------------------------------------------------------------- stopping

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        tree = {**self._tree, **(_descendants(os.getpid()) if self.owned else {})}
        try:
            self._ray.shutdown()
        finally:
            if self.owned:
                _stop_tree(tree)
                if self._temp_dir:
                    shutil.rmtree(self._temp_dir, ignore_errors=True)


def _stop_tree(tree: dict[int, int], grace_s: float = 5.0) -> None:
    """SIGTERM, then SIGKILL after ``grace_s``, every process of ``tree`` still alive (by PID and
    start time, so a reused PID is never hit); reaps our own children."""
    alive = {p: s for p, s in tree.items() if _same_process(p, s)}
    for p in alive:
        try:
            os.kill(p, signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace_s
    while alive and time.monotonic() < deadline:
        _reap(alive)
        alive = {p: s for p, s in alive.items() if _same_process(p, s)}
        if alive:
            time.sleep(0.05)
    for p in alive:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    time.sleep(0.05)
    _reap(tree)


def _reap(pids: dict[int, int]) -> None:
    """Collect the exit status of those of ``pids`` that are our own exited children."""
    for p in pids:
        try:
            os.waitpid(p, os.WNOHANG)
        except ChildProcessError:
            pass
