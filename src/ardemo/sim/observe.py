"""Where the block is while a recording is replayed: the eyes of a closed-loop demonstrator.

A person demonstrating a push watches the block and re-aims after every leg. The synthetic
demonstrator (``ardemo.demonstrator``, which may not import ``sim``) gets that view from a
callback: :class:`BlockObserver` replays what has been recorded with the judge's own delta-joint
replay (:func:`~ardemo.sim.replay.replay_episode`, the same physics that decides success) and
reads the block's pose at the times asked for. Times are the episode's own clock (``/time``, s);
poses are in the robot base frame (m, quaternion w, x, y, z).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..errors import TaskError
from .env import FetchJointEnv
from .replay import replay_episode
from .scene import FetchSim


class BlockObserver:
    """``observer(episode, times) -> [(block_pos (3,), block_quat (4,)), ...]``, one per time.

    Replays ``episode`` once (our joint-driven env, its own timing, no settling) and samples the
    block after the first physics step at or past each time (times past the end give the pose at
    the end). One :class:`FetchJointEnv` is made on first use and reused; :meth:`close` it.
    """

    def __init__(self) -> None:
        self._envs: dict[str, FetchJointEnv] = {}
        self.replays = 0
        """How many replays this observer has run (the closed loop's cost)."""

    def __call__(self, episode: Episode, times: Sequence[float]) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        if episode.task not in ("push", "pick_place"):
            raise TaskError(f"a {episode.task} scene has no block to observe.")
        env = self._envs.get(episode.task) or self._envs.setdefault(episode.task, FetchJointEnv(episode.task))
        want = np.asarray(times, dtype=np.float64)
        order = np.argsort(want, kind="stable")
        t0 = float(episode.time[0])
        seen: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = [None] * len(want)
        nxt = [0]

        def look(sim: FetchSim) -> None:
            while nxt[0] < len(order) and t0 + sim.data.time >= want[order[nxt[0]]] - 1e-9:
                seen[order[nxt[0]]] = (sim.block_pos(), sim.block_quat())
                nxt[0] += 1

        replay_episode(episode, env=env, settle=0.0, on_physics_step=look)
        self.replays += 1
        end = (env.sim.block_pos(), env.sim.block_quat())
        return [s if s is not None else (end[0].copy(), end[1].copy()) for s in seen]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    def __enter__(self) -> "BlockObserver":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
