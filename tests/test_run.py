"""The executor (ardemo.run): in-process, local worker processes and a real local Ray.

Ray is started once for the module (2 CPUs, advertised on 127.0.0.1; only loopback is ever
connected to) and the last Ray test closes it and checks that every process it started is gone.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ardemo.run import Cancelled, InlineExecutor, ProcessExecutor, RunError, make_executor


def root_or_fail(x: float) -> tuple[float, int]:
    """sqrt(x) and the worker's pid; a negative x raises (a failing item)."""
    time.sleep(0.02)
    return math.sqrt(x), os.getpid()


def die_on_three(x: int) -> int:
    """Item 3 kills its worker process outright (as a crash in native code would)."""
    if x == 3:
        os._exit(7)
    time.sleep(0.05)
    return x * 10


ITEMS = [4.0, 9.0, -1.0, 16.0, 25.0, -4.0]


def check_outcomes(outcomes) -> set[int]:
    assert [o.index for o in outcomes] == list(range(len(ITEMS)))
    assert [o.item for o in outcomes] == ITEMS
    for o in outcomes:
        if o.item < 0:
            assert not o.ok and o.value is None
            assert o.error.startswith("ValueError: math domain error")
            assert "math.sqrt" in o.traceback
        else:
            assert o.ok and o.value[0] == math.sqrt(o.item)
    return {o.value[1] for o in outcomes if o.ok}


def test_make_executor_picks_the_backend_and_rejects_bad_workers():
    with make_executor(workers=1) as ex:
        assert isinstance(ex, InlineExecutor)
    with make_executor(workers=2) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.workers == 2 and ex.describe() == "on 2 local worker processes"
    with make_executor() as ex:
        assert ex.workers == len(os.sched_getaffinity(0))
    for bad in (0, -2):
        with pytest.raises(RunError, match="positive"):
            make_executor(workers=bad)
    with pytest.raises(RunError, match="does not apply"):
        make_executor(workers=2, ray="127.0.0.1:1")


def test_inline_runs_here_and_keeps_going_after_a_failure():
    seen = []
    with make_executor(workers=1) as ex:
        outcomes = ex.map(root_or_fail, ITEMS, progress=lambda d, t: seen.append((d, t)))
    assert check_outcomes(outcomes) == {os.getpid()}
    assert seen == [(k, len(ITEMS)) for k in range(1, len(ITEMS) + 1)]


def test_process_pool_uses_other_processes_and_reports_failures_per_item():
    with make_executor(workers=2) as ex:
        outcomes = ex.map(root_or_fail, ITEMS)
        again = ex.map(root_or_fail, [1.0])  # the pool is reused for a second job
    pids = check_outcomes(outcomes)
    assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert again[0].value[1] in pids


def test_a_dead_worker_fails_its_item_and_a_fresh_pool_finishes_the_job():
    with make_executor(workers=2) as ex:
        outcomes = ex.map(die_on_three, list(range(8)))
    assert not outcomes[3].ok and "worker process died" in outcomes[3].error
    # the item running beside the dying one is retried on a fresh pool: only item 3 fails
    assert [o.item for o in outcomes if not o.ok] == [3]
    assert all(o.value == o.item * 10 for o in outcomes if o.ok)


CTRL_C_SCRIPT = textwrap.dedent(
    """
    import json, os, signal, sys, time
    # A job started in the background by a non-interactive shell (as a CI runner may start the
    # suite) inherits SIGINT ignored; Ctrl-C from a terminal acts on the default handler.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.path.insert(0, {tests!r})
    from ardemo.run import Cancelled, make_executor
    from test_run import slow
    ex = make_executor(workers=2)
    pids = []
    def progress(done, total):
        if done == 2:
            pids.extend(p.pid for p in ex._pool._processes.values())
            print(json.dumps({{"pids": pids}}), flush=True)
    try:
        ex.map(slow, list(range(200)), progress=progress)
    except Cancelled as c:
        print(json.dumps({{"cancelled": len(c.outcomes), "total": c.total}}), flush=True)
        sys.exit(130)
    """
)


def slow(x: int) -> int:
    time.sleep(0.3)
    return x


def test_ctrl_c_cancels_the_job_and_stops_the_workers():
    import json

    script = CTRL_C_SCRIPT.format(tests=str(Path(__file__).parent))
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = json.loads(proc.stdout.readline())
        assert len(first["pids"]) == 2
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    last = json.loads(out.strip().splitlines()[-1])
    assert last["total"] == 200 and 2 <= last["cancelled"] < 50
    time.sleep(0.2)
    for pid in first["pids"]:
        assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text().split(")")[1][:3]


# ------------------------------------------------------------------------- jobs over episodes

ARDEMO = str(Path(sys.executable).with_name("ardemo"))


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """A dataset of four synthetic reach3 demonstrations (recorded through the live pipeline)."""
    from ardemo.demonstrator.record import synthesize_dataset
    from ardemo.dataset import Dataset

    path = tmp_path_factory.mktemp("jobs") / "raw"
    with Dataset.create(path) as ds:
        synthesize_dataset(ds, "reach3", 4, seed=3)
    return path


def check_one_dataset(path: Path, n: int) -> list:
    """The dataset at ``path`` holds ``n`` episodes whose catalog agrees with the files."""
    from ardemo.dataset import Dataset

    with Dataset.open(path) as ds:
        assert ds.recover() == [] and ds.problems == []
        rows = ds.catalog()
        assert len(rows) == n == len(list((path / "episodes").glob("*.h5")))
        assert not list((path / "episodes").glob(".*"))  # no journals or temporary files left
        return rows


def test_process_cli_fans_out_on_two_workers_into_one_dataset(raw, tmp_path):
    out = tmp_path / "proc"
    r = subprocess.run([ARDEMO, "process", str(raw), "--out", str(out), "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "on 2 local worker processes" in r.stdout and "4 episodes" in r.stdout
    rows = check_one_dataset(out, 4)
    assert all(row.parent and row.metrics.get("method") for row in rows)


# ------------------------------------------------------------------------------------ Ray

ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'ardemo[ray]'")


@pytest.fixture(scope="module")
def local_ray():
    ex = make_executor(workers=2, ray="local")
    yield ex
    ex.close()


def test_local_ray_runs_items_in_ray_workers_on_loopback(local_ray):
    assert local_ray.address.startswith("127.0.0.1:") and local_ray.workers == 2
    assert local_ray.describe().startswith("on a local Ray at 127.0.0.1:")
    assert not any(Path.home().joinpath(p).exists() for p in (".ray/auth_token",))
    seen = []
    outcomes = local_ray.map(root_or_fail, ITEMS, progress=lambda d, t: seen.append(d))
    pids = check_outcomes(outcomes)
    assert os.getpid() not in pids
    assert sorted(seen) == list(range(1, len(ITEMS) + 1))


def test_a_second_driver_joins_the_cluster_by_its_loopback_address(local_ray):
    script = textwrap.dedent(
        f"""
        import sys, os
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from ardemo.run import make_executor
        from test_run import root_or_fail
        with make_executor(ray={local_ray.address!r}) as ex:
            out = ex.map(root_or_fail, [36.0, -1.0])
            print(ex.workers, out[0].value[0], out[1].error, ex.owned)
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[:3] == ["2", "6.0", "ValueError:"] and r.stdout.split()[-1] == "False"


def test_joining_nothing_is_one_sentence():
    r = subprocess.run(
        [sys.executable, "-c", "from ardemo.run import make_executor\ntry:\n make_executor(ray='127.0.0.1:9')\nexcept Exception as e:\n print(type(e).__name__, e)"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.stdout.startswith("RunError could not join the Ray cluster at 127.0.0.1:9: nothing answers there"), r.stdout + r.stderr[-1000:]


def test_process_and_replay_under_ray_land_in_one_dataset_and_failures_do_not_sink_them(local_ray, raw, tmp_path):
    from ardemo.dataset import Dataset
    from ardemo.processing import process_dataset

    with Dataset.open(raw) as src, Dataset.create(tmp_path / "proc") as dst:
        ids = src.ids()
        failures: list = []
        results = process_dataset(src, dst, "paper", ids=[*ids[:2], "no-such-episode", *ids[2:]], executor=local_ray, failures=failures)
    assert [r.source_id for r in results] == ids
    assert [f.source_id for f in failures] == ["no-such-episode"] and "unknown episode id" in failures[0].error
    rows = check_one_dataset(tmp_path / "proc", 4)
    assert sorted(r.parent for r in rows) == sorted(ids)
    # a second driver (the CLI) joins this Ray through its loopback address and replays them
    out = tmp_path / "replay.json"
    r = subprocess.run([ARDEMO, "replay", str(tmp_path / "proc"), "--ray", local_ray.address, "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "on the Ray cluster at 127.0.0.1:" in r.stdout
    import json

    got = json.loads(out.read_text())
    assert len(got) == 8 and {g["episode"] for g in got} == {row.id for row in rows}
    assert sum(g["success"] for g in got) >= 6


def test_generate_under_ray_writes_every_item_into_one_dataset(local_ray, raw, tmp_path):
    from ardemo.dataset import Dataset
    from ardemo.generate import generate_dataset

    with Dataset.open(raw) as src, Dataset.create(tmp_path / "gen") as out:
        source = src.ids()[0]
        rep = generate_dataset(src, out, 3, episodes=[source], executor=local_ray)
    assert rep.failures == [] and len(rep.results) == 3
    rows = check_one_dataset(tmp_path / "gen", 3)
    assert {r.parent for r in rows} == {source} and all(r.source == "generated" and r.verdict for r in rows)


def test_closing_the_local_ray_stops_every_process_it_started(local_ray):
    from ardemo.run.ray_backend import _descendants

    tree = _descendants(os.getpid())
    names = {Path(f"/proc/{p}/comm").read_text().strip() for p in tree if Path(f"/proc/{p}/comm").exists()}
    assert {"gcs_server", "raylet"} <= names
    temp = Path(local_ray._temp_dir)
    assert temp.is_dir()
    local_ray.close()
    time.sleep(0.2)
    left = [p for p in tree if Path(f"/proc/{p}").exists() and "Z" not in Path(f"/proc/{p}/stat").read_text().split(")")[1][:3]]
    assert left == []
    assert not temp.exists()
    with pytest.raises(RunError, match="closed"):
        local_ray.map(root_or_fail, [1.0])
