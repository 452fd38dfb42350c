"""Process whole datasets: every episode through one method, metrics into the output catalog."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .methods import Method, make_method, method_label, process_episode
from .metrics import DEFAULT_TOLERANCE_S, aggregate_metrics, episode_metrics

if TYPE_CHECKING:  # the store is only needed for its type here
    from ..dataset import Dataset


@dataclass(frozen=True)
class ProcessResult:
    """One processed episode: where it came from, where it went, and its metrics."""

    source_id: str
    id: str
    task: str
    n_raw: int
    n_processed: int
    n_keys: int
    metrics: dict[str, Any]


@dataclass(frozen=True)
class ProcessJob:
    """One item of ``process_dataset`` over an executor: process the episode ``eid`` of the
    dataset at ``src`` with ``method``/``params`` and write it, with its metrics, into the dataset
    at ``out`` (which many workers write into at once). Picklable."""

    src: str
    out: str
    method: str
    params: tuple[tuple[str, Any], ...] = ()
    tolerance_s: float = DEFAULT_TOLERANCE_S

    def __call__(self, eid: str, src: "Dataset | None" = None, out: "Dataset | None" = None, method: Method | None = None) -> ProcessResult:
        from ..dataset.worker import dataset_in_worker

        src = src or dataset_in_worker(self.src)
        out = out or dataset_in_worker(self.out, create=True, robot=src.robot)
        m = method or make_method(self.method, dict(self.params))
        raw = src.load(eid)
        proc = process_episode(raw, m)
        metrics = episode_metrics(raw, proc, self.tolerance_s)
        new_id = out.write_episode(proc)
        out.set_metrics(new_id, metrics)
        return ProcessResult(
            source_id=eid, id=new_id, task=raw.task, n_raw=len(raw), n_processed=len(proc),
            n_keys=0 if proc.keys is None else int(proc.keys.shape[0]), metrics=metrics,
        )


@dataclass(frozen=True)
class ProcessFailure:
    """A source episode that could not be processed (one sentence); the job went on."""

    source_id: str
    error: str


def process_dataset(
    src: "Dataset",
    out: "Dataset",
    method: str | Method = "paper",
    params: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
    task: str | None = None,
    tolerance_s: float = DEFAULT_TOLERANCE_S,
    *,
    ids: Iterable[str] | None = None,
    executor: Any = None,
    failures: list[ProcessFailure] | None = None,
) -> list[ProcessResult]:
    """Process every episode of ``src`` (or of one ``task``, or ``ids``) with ``method`` and
    write the results to ``out``, with their metrics in ``out``'s catalog. ``progress(done,
    total)`` is called after each episode. The method and parameters are checked before anything
    is written.

    ``executor``: an ``ardemo.run`` executor to fan the episodes out on (None: this process;
    ``method`` must then be a name). ``failures``: collects the episodes that failed while the
    job goes on; without it the first failure raises (an ``ArdemoError``).
    """
    from ..errors import ArdemoError

    m = make_method(method, params) if isinstance(method, str) else method
    episode_ids = list(ids) if ids is not None else list(src.ids(task=task))
    clean = tuple(sorted((k, v) for k, v in (params or {}).items() if v is not None))
    job = ProcessJob(str(src.path), str(out.path), method if isinstance(method, str) else method_label(m), clean, tolerance_s)
    results: list[ProcessResult] = []
    lost: list[ProcessFailure] = []
    if executor is None:
        for i, eid in enumerate(episode_ids):
            try:
                results.append(job(eid, src=src, out=out, method=m))
            except ArdemoError as e:
                if failures is None:
                    raise
                lost.append(ProcessFailure(eid, str(e)))
            if progress is not None:
                progress(i + 1, len(episode_ids))
    else:
        if not isinstance(method, str):
            raise ArdemoError("a job fanned out to workers names its method (e.g. 'paper'), not a method object")
        for o in executor.map(job, episode_ids, progress=progress):
            if o.ok:
                results.append(o.value)
            else:
                lost.append(ProcessFailure(o.item, o.error))
        if lost and failures is None:
            raise ArdemoError(f"episode {lost[0].source_id} could not be processed: {lost[0].error}")
    if failures is not None:
        failures.extend(lost)
    return results


def summarize(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Aggregate per-episode metric dicts by (task, method), sorted; see :func:`aggregate_metrics`."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        if r:
            groups[(str(r.get("task", "?")), str(r.get("method", "?")))].append(r)
    return [aggregate_metrics(groups[k]) for k in sorted(groups)]


def dataset_summary(ds: "Dataset") -> list[dict[str, Any]]:
    """The catalog's metrics of ``ds`` aggregated per task and method (episodes without metrics
    are skipped)."""
    rows = []
    for row in ds.catalog():
        m = dict(getattr(row, "metrics", None) or {})
        if m:
            m.setdefault("task", getattr(row, "task", "?"))
            rows.append(m)
    return summarize(rows)


__all__ = ["ProcessFailure", "ProcessJob", "ProcessResult", "dataset_summary", "method_label", "process_dataset", "summarize"]
