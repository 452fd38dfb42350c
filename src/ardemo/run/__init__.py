"""ardemo.run: one executor interface for jobs over many items (episodes, scenes, rollouts).

::

    from ardemo.run import make_executor

    with make_executor(workers=None, ray=None) as ex:      # None: one local process per core
        outcomes = ex.map(fn, items, progress=lambda done, total: ...)
    for o in outcomes:                                     # item order; one failure sinks nothing
        o.value if o.ok else o.error

Backends: :class:`InlineExecutor` (this process), :class:`ProcessExecutor` (local worker
processes), :class:`RayExecutor` (``ray="local"`` starts Ray here, ``ray="host:port"`` joins a
cluster). ``fn`` and the items must pickle; ``fn`` runs in the workers, so a job writes its
results where every worker can reach them (an ardemo dataset is multi-process safe) and returns
small values. Ctrl-C raises :class:`Cancelled` (a KeyboardInterrupt) once the work in flight is
stopped. This room imports nothing of ardemo (DESIGN.md); its errors are :class:`RunError`.
"""

from __future__ import annotations

from .base import Executor, Progress
from .errors import Cancelled, RunError
from .local import InlineExecutor, ProcessExecutor, cpu_count
from .outcome import Outcome


def make_executor(workers: int | None = None, ray: str | None = None, *, start_method: str = "spawn") -> Executor:
    """The executor for ``--workers W`` / ``--ray ADDRESS|local``.

    ``ray=None``: ``workers`` local processes (None = one per core; 1 = in this process).
    ``ray="local"``: start a Ray on this machine with ``workers`` CPUs (None = cores).
    ``ray="host:port"`` (or ``"auto"``): join that cluster (``workers`` must be None: the
    cluster's CPUs decide). Raises :class:`RunError` for a bad combination or when Ray is
    missing or cannot be reached.
    """
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise RunError(f"--workers must be a positive number of processes, got {workers!r}")
    if ray is None:
        n = cpu_count() if workers is None else workers
        return InlineExecutor() if n == 1 else ProcessExecutor(n, start_method=start_method)
    from .ray_backend import RayExecutor

    ray = ray.strip()
    if not ray:
        raise RunError("--ray needs 'local' or the address of a running Ray cluster (host:port)")
    if ray == "local":
        return RayExecutor.start_local(cpu_count() if workers is None else workers)
    if workers is not None:
        raise RunError("--workers does not apply when joining a Ray cluster: its CPUs decide")
    return RayExecutor.join(ray)


__all__ = ["Cancelled", "Executor", "InlineExecutor", "Outcome", "ProcessExecutor", "Progress", "RunError", "cpu_count", "make_executor"]
