"""The executor interface: run one function over many items, one :class:`Outcome` per item.

An executor is made once (:func:`ardemo.run.make_executor`), used for one or more jobs with
:meth:`Executor.map`, and closed (it is a context manager). The function and every item must
be picklable (a module-level function, or an instance of a module-level class, e.g. a dataclass
holding the job's parameters) because local workers and Ray workers are other processes.

Each backend only says how to submit one item and how to wait for some of them; the windowed
loop here is shared: at most ``window`` items are in flight (so a job of 10^5 items does not
queue 10^5 tasks, and Ctrl-C has little to cancel), outcomes arrive as they finish, an item
whose worker died (:class:`~ardemo.run.outcome.Lost`) is tried once more, alone, before it is
reported failed (the items beside it in a dying pool are innocent), and a
KeyboardInterrupt cancels what is in flight, stops the workers and is re-raised as
:class:`Cancelled` (a ``KeyboardInterrupt``) holding the outcomes that did finish.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .errors import Cancelled
from .outcome import Lost, Outcome, _Done, failed, outcome

MAX_ATTEMPTS = 2
"""Tries of an item whose worker died under it."""

Progress = Callable[[int, int], None]
"""``progress(done, total)``: called after each item finishes (failed ones count as done)."""


class Executor:
    """Base class: subclasses implement ``_prepare``, ``_submit``, ``_wait``, ``_cancel``."""

    kind: str = "?"
    """``inline``, ``processes`` or ``ray``."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        """How many items run at once."""
        self._closed = False

    # ---------------------------------------------------------------- public

    def map(
        self,
        fn: Callable[[Any], Any],
        items: Iterable[Any],
        *,
        progress: Progress | None = None,
        on_outcome: Callable[[Outcome], None] | None = None,
    ) -> list[Outcome]:
        """Run ``fn(item)`` for every item; the outcomes in item order.

        ``progress(done, total)`` and ``on_outcome(outcome)`` are called in this process as
        items finish (in completion order). A failing item gives an outcome with ``error`` set;
        the job goes on. Ctrl-C raises :class:`Cancelled` after stopping the work in flight.
        """
        items = list(items)
        done: list[Outcome] = []

        def record(o: Outcome) -> None:
            done.append(o)
            if on_outcome is not None:
                on_outcome(o)
            if progress is not None:
                progress(len(done), len(items))

        try:
            for o in self._run(fn, items):
                record(o)
        except KeyboardInterrupt:
            raise Cancelled(sorted(done, key=lambda o: o.index), len(items)) from None
        return sorted(done, key=lambda o: o.index)

    def describe(self) -> str:
        """Where the work runs, e.g. ``on 2 local worker processes``, ``in this process``."""
        return self.kind

    def close(self) -> None:
        """Stop the workers this executor started (idempotent)."""
        self._closed = True

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- backends

    @property
    def window(self) -> int:
        """Items kept in flight at once."""
        return max(1, 2 * self.workers)

    def _prepare(self, fn: Callable[[Any], Any]) -> Any:
        """What ``_submit`` sends for ``fn`` (e.g. a Ray object ref, put once per job)."""
        return fn

    def _submit(self, fn: Any, item: Any) -> Any:
        """Start one item; a handle to wait on."""
        raise NotImplementedError

    def _wait(self, handles: list[Any]) -> list[tuple[Any, _Done | str]]:
        """Block until at least one handle finished; ``(handle, done-or-error-sentence)`` each
        (a :class:`Lost` sentence: the worker died, the item may be retried)."""
        raise NotImplementedError

    def _cancel(self, handles: list[Any]) -> None:
        """Stop the items in flight (after Ctrl-C)."""

    def _run(self, fn: Callable[[Any], Any], items: list[Any]) -> Iterator[Outcome]:
        if self._closed:
            from .errors import RunError

            raise RunError(f"this executor ({self.describe()}) was closed")
        prepared = self._prepare(fn)
        pending = iter(enumerate(items))
        retry: list[tuple[int, Any, int]] = []
        flight: dict[Any, tuple[int, Any, int]] = {}
        try:
            while True:
                while len(flight) < self.window and not any(a > 1 for _, _, a in flight.values()):
                    if retry:  # a second try runs alone, so it cannot be taken down by another
                        if flight:
                            break
                        nxt = retry.pop(0)
                    else:
                        fresh = next(pending, None)
                        if fresh is None:
                            break
                        nxt = (fresh[0], fresh[1], 1)
                    flight[self._submit(prepared, nxt[1])] = nxt
                if not flight:
                    return
                for handle, res in self._wait(list(flight)):
                    index, item, attempt = flight.pop(handle)
                    if isinstance(res, Lost) and attempt < MAX_ATTEMPTS:
                        retry.append((index, item, attempt + 1))
                        continue
                    yield failed(index, item, res) if isinstance(res, str) else outcome(index, item, res)
        except BaseException:
            self._cancel(list(flight))
            raise
