"""Crash safety, for real: a recording process is SIGKILLed and the dataset must come back whole.

The child processes build every array deterministically from a seed (the code in GEN below runs
in both the child and this test), so the parent can check what was read back bit for bit.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ardemo.dataset import SAMPLE_ARRAYS, Dataset, read_episode

GEN = textwrap.dedent(
    """
    import numpy as np
    from ardemo.dataset import Episode, EpisodeMeta

    J = 26        # hand joints
    BLOCK = 4096  # rows of random values, repeated for long recordings

    def block(seed):
        rng = np.random.default_rng(seed)
        pinch = rng.uniform(0, 0.1, BLOCK).astype(np.float32)
        pinch[::11] = np.nan
        return dict(
            ee_pos=rng.normal(size=(BLOCK, 3)), ee_quat=rng.normal(size=(BLOCK, 4)),
            joints=rng.normal(size=(BLOCK, 7)), gripper=rng.integers(0, 2, BLOCK).astype(np.uint8),
            pinch=pinch, tracked=rng.random(BLOCK) > 0.2,
            ik_error=rng.uniform(0, 0.01, BLOCK).astype(np.float32),
            hand=rng.normal(size=(BLOCK, J, 7)).astype(np.float32),
        )

    def meta(seed, k):
        return EpisodeMeta(id=f"ep{seed}-{k}", task="pick_place", joint_names=[f"j{i}" for i in range(7)],
                           source="synthetic", operator="bot", created=f"2026-01-01T00:00:0{k}+00:00",
                           fixed_joints={"torso_lift_joint": 0.15})

    def scene(seed, k):
        return {"block_pos": np.array([0.1 * seed, 0.2, 0.3 + k]), "goal_pos": np.array([0.5, -0.1, 0.42])}

    def episode(seed, k, n, hand=True):
        # the first n samples of episode k: time i * 4 ms, values from the block of (seed, k)
        b = block(seed * 100 + k)
        idx = np.arange(n) % BLOCK
        arrays = {name: a[idx] for name, a in b.items()}
        if not hand:
            arrays.pop("hand")
        return Episode(meta=meta(seed, k), time=np.arange(n) * 0.004, scene=scene(seed, k), **arrays)

    def append_row(w, b, i, hand=True):
        j = i % BLOCK
        w.append(i * 0.004, b["ee_pos"][j], b["ee_quat"][j], b["joints"][j], int(b["gripper"][j]),
                 float(b["pinch"][j]), bool(b["tracked"][j]), float(b["ik_error"][j]),
                 hand=b["hand"][j] if hand else None)
    """
)
gen: dict = {}
exec(GEN, gen)

CHILD = GEN + textwrap.dedent(
    """
    import sys, time
    from ardemo.dataset import Dataset

    path, seed, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    hand = mode != "fast"
    ds = Dataset.open_or_create(path)
    for k in range(2):  # two finished episodes
        n = 300 + 50 * k
        b = block(seed * 100 + k)
        with ds.begin_episode(meta(seed, k), hand_joints=J, scene=scene(seed, k)) as w:
            for i in range(n):
                append_row(w, b, i)
            w.set_truth(ee_pos=episode(seed, k, n).ee_pos * 0.5, event_time=[0.1, 0.9], event_kind=[2, 3])
        print("DONE", w.id, flush=True)
    b = block(seed * 100 + 2)
    w = ds.begin_episode(meta(seed, 2), hand_joints=J if hand else None, scene=scene(seed, 2))
    print("BEGUN", w.id, flush=True)
    t0 = time.monotonic()
    i = 0
    marked = False
    while True:
        append_row(w, b, i, hand)
        i += 1
        if mode == "fast":  # as fast as possible; only the writer's own 1 s flushing
            if i % 2000 == 0:
                print("AT", i, flush=True)
        else:  # ~250 Hz, explicit flushes
            time.sleep(0.004)
            if i % 25 == 0:
                w.flush()
                print("FLUSHED", i, flush=True)
            elif i % 5 == 0:
                print("AT", i, flush=True)
        if not marked and time.monotonic() - t0 > 2.2:
            print("MARK", flush=True)
            marked = True
    """
)


def assert_bit_identical(a, b, n: int | None = None) -> None:
    """Per-sample arrays of ``a`` equal the first n of ``b`` byte for byte."""
    for name in list(SAMPLE_ARRAYS) + ["hand"]:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            y = y if n is None else y[:n]
            assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), name


class Child:
    """A child process whose stdout lines are collected with their arrival times."""

    def __init__(self, script: Path, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, str(script), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[tuple[float, str]] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            self.lines.append((time.monotonic(), line.strip()))

    def wait_for(self, word: str, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not any(line.startswith(word) for _, line in self.lines):
            if self.proc.poll() is not None or time.monotonic() > end:
                self._t.join(1)
                raise AssertionError(f"child never printed {word}: rc={self.proc.poll()} "
                                     f"stderr={self.proc.stderr.read() if self.proc.poll() is not None else ''}")
            time.sleep(0.01)

    def kill(self) -> float:
        self.proc.send_signal(signal.SIGKILL)
        t = time.monotonic()
        assert self.proc.wait(10) == -signal.SIGKILL
        self._t.join(5)
        return t

    def count(self, word: str, before: float) -> int:
        """The largest sample count the child reported with ``word`` before time ``before``."""
        return max([int(s.split()[1]) for t, s in self.lines if s.startswith(word + " ") and t < before] or [0])


@pytest.mark.parametrize("mode,drop_journal", [("paced", False), ("fast", False), ("paced", True)],
                         ids=["paced-flushes", "fast-no-explicit-flush", "journal-lost-live-view-fallback"])
def test_sigkill_mid_episode_leaves_a_whole_dataset(tmp_path: Path, mode: str, drop_journal: bool) -> None:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path = tmp_path / "data"
    seed = 7
    child = Child(script, str(path), str(seed), mode)
    child.wait_for("MARK")

    # while the child records, another process may open the dataset: the live episode is left alone
    with Dataset.open(path) as d:
        assert d.ids() == ["ep7-0", "ep7-1"]
        assert d.problems == []
    assert (path / "episodes" / ".ep7-2.journal").exists()

    time.sleep(0.3)
    t_kill = child.kill()
    flushed = child.count("FLUSHED", before=t_kill)  # flush() returned before this many were reported
    appended_1s_before = max(child.count("AT", before=t_kill - 1.3), child.count("FLUSHED", before=t_kill - 1.3))
    assert appended_1s_before > 0
    if drop_journal:
        (path / "episodes" / ".ep7-2.journal").unlink()

    with Dataset.open(path) as d:
        assert d.problems == []
        assert d.ids() == ["ep7-0", "ep7-1", "ep7-2"]
        for k in range(2):
            n = 300 + 50 * k
            want = gen["episode"](seed, k, n)
            got = d.load(f"ep7-{k}")
            assert got.meta.complete is True
            assert_bit_identical(got, want)
            assert got.truth_ee_pos.tobytes() == (want.ee_pos * 0.5).tobytes()
            assert got.truth_event_kind.tolist() == [2, 3]
            assert got.scene["block_pos"].tobytes() == want.scene["block_pos"].tobytes()

        part = d.load("ep7-2")
        n = len(part)
        assert part.meta.complete is False
        assert n >= flushed and n >= appended_1s_before
        assert_bit_identical(part, gen["episode"](seed, 2, n, hand=mode != "fast"))
        assert part.meta.operator == "bot" and part.meta.fixed_joints == {"torso_lift_joint": 0.15}
        if not drop_journal:
            assert part.scene["goal_pos"].tolist() == [0.5, -0.1, 0.42]

        # the catalog agrees with the files, and nothing half-done is left behind
        rows = {r.id: r for r in d.catalog(recording=None)}
        files = sorted(p.name for p in (path / "episodes").iterdir())
        assert files == ["ep7-0.h5", "ep7-1.h5", "ep7-2.h5"]
        for eid, r in rows.items():
            ep = read_episode(path / "episodes" / f"{eid}.h5")
            assert (r.n_samples, r.complete, r.recording) == (len(ep), ep.meta.complete, False)
            assert r.duration_s == pytest.approx(ep.duration)
        assert d.recover() == []  # a second pass finds nothing to do


ATOMIC_CHILD = GEN + textwrap.dedent(
    """
    import sys
    from ardemo.dataset import Dataset
    path = sys.argv[1]
    ds = Dataset.open_or_create(path)
    a, b = episode(1, 0, 3000), episode(2, 0, 3000)
    a.meta.id = b.meta.id = "same"
    k = 0
    while True:  # overwrite one episode, alternately A and B, and record-and-finalize new ones
        ds.write_episode(a if k % 2 == 0 else b, overwrite=True)
        blk = block(300 + k)
        w = ds.begin_episode(meta(3, k), hand_joints=J, flush_interval_s=0.01)
        for i in range(400):
            append_row(w, blk, i)
        w.finalize()
        print("LOOP", k, flush=True)
        k += 1
    """
)


def test_sigkill_during_writes_never_exposes_a_half_written_final_file(tmp_path: Path) -> None:
    script = tmp_path / "child.py"
    script.write_text(ATOMIC_CHILD)
    path = tmp_path / "data"
    child = Child(script, str(path))
    child.wait_for("LOOP")
    time.sleep(0.2 + np.random.default_rng().uniform(0, 0.5))
    child.kill()
    finished = child.count("LOOP", before=time.monotonic() + 1)

    # every final-name file is whole, before any recovery
    same = read_episode(path / "episodes" / "same.h5")
    a, b = gen["episode"](1, 0, 3000), gen["episode"](2, 0, 3000)
    assert same.time.tobytes() == a.time.tobytes()
    assert same.hand.tobytes() in (a.hand.tobytes(), b.hand.tobytes())
    finals = [p for p in (path / "episodes").iterdir() if not p.name.startswith(".")]
    for p in finals:
        read_episode(p)

    with Dataset.open(path) as d:
        assert d.problems == []
        recs = [i for i in d.ids() if i != "same"]
        assert len(recs) >= finished + 1
        for eid in recs:
            k = int(eid.split("-")[1])
            got = d.load(eid)
            want = gen["episode"](3, k, 400)
            want_block = gen["block"](300 + k)
            n = len(got)
            if k <= finished:
                assert got.meta.complete is True and n == 400
            else:  # killed while recording it (recovered, incomplete) or while/after finalizing it
                assert k == finished + 1 and n <= 400 and (got.meta.complete is False or n == 400)
            assert got.hand.tobytes() == want_block["hand"][:n].tobytes()
            assert got.time.tobytes() == want.time[:n].tobytes()
        assert [p.name for p in (path / "episodes").iterdir() if p.name.startswith(".")] == []  # temp files cleaned
        assert sorted(d.ids()) == sorted(p.stem for p in (path / "episodes").iterdir())


def _killed_while_recording(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A writer process SIGKILLed 0.3 s into a take: (dataset, its episodes folder, the journal)."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path = tmp_path / "data"
    child = Child(script, str(path), "1", "paced")
    child.wait_for("BEGUN")
    time.sleep(0.3)
    child.kill()
    episodes = path / "episodes"
    return path, episodes, next(p for p in episodes.iterdir() if p.name.endswith(".journal"))


def test_a_writer_killed_between_publishing_its_journal_and_removing_the_stub_leaves_no_stub(tmp_path: Path) -> None:
    """The journal is published as a hard link of ``.<id>.journal.init`` and the stub unlinked
    after: a SIGKILL between the two leaves both. Recovery must not keep the dead stub for 60 s."""
    path, episodes, journal = _killed_while_recording(tmp_path)
    stub = journal.with_name(journal.name + ".init")
    os.link(journal, stub)  # the state of a writer killed right after os.link(init, journal)
    with Dataset.open(path) as d:
        assert d.problems == []
        eid = journal.name[1 : -len(".journal")]
        assert eid in d.ids() and d.load(eid).meta.complete is False
    assert [p.name for p in episodes.iterdir() if p.name.startswith(".")] == []


def test_a_writer_killed_before_publishing_its_journal_leaves_no_stub(tmp_path: Path) -> None:
    """Killed while writing or fsyncing its header (after locking the stub, before os.link): the
    stub holds a header and no journal exists. Its free lock and its content show the writer is
    dead, so recovery removes it at once (an empty stub may be a live writer about to lock it)."""
    path, episodes, journal = _killed_while_recording(tmp_path)
    eid = journal.name[1 : -len(".journal")]
    stub = journal.with_name(journal.name + ".init")
    os.rename(journal, stub)  # the state of a writer killed right before os.link(init, journal)
    for p in episodes.iterdir():  # nor had it created its live view yet
        if p.name.endswith(".h5.partial"):
            p.unlink()
    empty = episodes / ".reach3-empty.journal.init"
    empty.touch()  # a writer between creating its stub and locking it: kept (until stale)
    with Dataset.open(path) as d:
        assert d.problems == []
        assert eid not in d.ids()
    assert not stub.exists() and empty.exists()
