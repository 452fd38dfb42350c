"""HTTP routes of the review loop (docs/protocol.md, "Review API"), and the end-of-take hook.

    ``GET  /review``                               the episode view page (operator console)
    ``GET  /api/review/episodes``                  episodes with verdicts and quality flags
                                                   (``?task=&operator=&source=&verdict=``)
    ``GET  /api/review/episodes/{id}``             one episode's data for the viewer
    ``POST /api/review/episodes/{id}/verdict``     ``{"verdict": "accepted"|"rejected"|null,
                                                   "reason": str, "by": str}``
    ``GET  /api/review/episodes/{id}/video``       its replay video (``DATASET/videos/<id>.mp4``)

The ``/api`` routes pass the server's guard like the rest of ``/api/*`` (Host and Origin checks,
the pairing token: ``?token=`` or the ``X-Ardemo-Token`` header). Blocking work (file reads, verdict rewrites, the quality replay) runs
on the server's pool, off the event loop. ``state`` is the server's shared state: this module uses
only its ``dataset``, ``run(fn, *args)`` and ``episodes_version``.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import BaseRoute, Route

from ..errors import ArdemoError
from ..review import assess_take, review_rows, set_verdicts
from ..review.viewer import episode_view, filter_options, video_path
from . import protocol as P

log = logging.getLogger("ardemo.server.review")


def _json(obj: Any, status_code: int = 200) -> Response:
    return Response(P.dumps(obj), status_code=status_code, media_type="application/json")


def review_routes(state: Any, guard: Any) -> list[BaseRoute]:
    """The review API's route group (``app.ROUTE_GROUPS``): every route behind ``guard.http``
    (Host, Origin, pairing token; the verdict POST as a mutating call). The page itself,
    ``/review``, is served with the other pages."""

    def guarded(fn, mutating: bool = False):
        async def endpoint(request: Request) -> Response:
            try:
                return await fn(request)
            except ArdemoError as exc:
                status = 404 if "unknown episode" in str(exc) else 400
                return JSONResponse({"error": str(exc)}, status_code=status)

        endpoint.__name__ = fn.__name__
        return guard.http(endpoint, mutating=mutating)

    async def list_episodes(request: Request) -> Response:
        q = request.query_params
        filters = {k: q.get(k) or None for k in ("task", "operator", "source", "verdict")}

        def work() -> dict[str, Any]:
            every = review_rows(state.dataset)
            shown = review_rows(state.dataset, **filters) if any(filters.values()) else every
            return {"episodes": shown, "filters": filter_options(every), "episodes_version": state.episodes_version}

        return _json(await state.run(work))

    async def one_episode(request: Request) -> Response:
        return _json(await state.run(episode_view, state.dataset, request.path_params["id"]))

    async def set_verdict(request: Request) -> Response:
        eid = request.path_params["id"]
        try:
            body = await request.json()
        except ValueError:
            body = None
        if not isinstance(body, dict) or "verdict" not in body:
            return JSONResponse({"error": 'the body must be JSON: {"verdict": "accepted"|"rejected"|null, "reason": "..."}.'}, status_code=400)
        verdict, reason, by = body.get("verdict"), body.get("reason", ""), body.get("by", "console")
        if not isinstance(reason, str) or not isinstance(by, str) or not (verdict is None or isinstance(verdict, str)):
            return JSONResponse({"error": "verdict must be a string or null; reason and by must be strings."}, status_code=400)

        def work() -> dict[str, Any]:
            set_verdicts(state.dataset, [eid], verdict, reason=reason, by=by[:200])
            view = episode_view(state.dataset, eid)
            return {k: view[k] for k in ("id", "verdict", "verdict_reason", "verdict_by", "verdict_at")}

        out = await state.run(work)
        state.episodes_version += 1
        return _json(out)

    async def video(request: Request) -> Response:
        p = video_path(state.dataset, request.path_params["id"]) if "/" not in request.path_params["id"] else None
        if p is None:
            return JSONResponse({"error": f"no replay video of {request.path_params['id']!r} in {state.dataset.path / 'videos'}."}, status_code=404)
        return FileResponse(p, media_type="video/mp4")

    return [
        Route("/api/review/episodes", guarded(list_episodes)),
        Route("/api/review/episodes/{id}", guarded(one_episode)),
        Route("/api/review/episodes/{id}/verdict", guarded(set_verdict, mutating=True), methods=["POST"]),
        Route("/api/review/episodes/{id}/video", guarded(video)),
    ]


def take_finished(state: Any, episode_id: str | None) -> "asyncio.Future[Any] | None":
    """The end-of-take hook: compute the take's quality flags (and apply the dataset's
    pre-rejection rules) on the server's pool, off the event loop; when done the episode list's
    version is bumped so consoles refresh. Returns the future (None for no take); errors are
    logged, never raised into the caller (the take is already safely on disk)."""
    if not episode_id:
        return None
    fut = asyncio.ensure_future(state.run(assess_take, state.dataset, episode_id))

    def done(f: "asyncio.Future[Any]") -> None:
        if f.cancelled():
            return
        exc = f.exception()
        if exc is not None:
            log.warning("quality flags of %s: %s", episode_id, exc)
            return
        state.episodes_version += 1
        res = f.result()
        if res.auto_rejected:
            log.info("take %s rejected by the quality rules: %s", episode_id, res.verdict_reason)

    fut.add_done_callback(done)
    return fut
