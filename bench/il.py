"""Imitation learning from synthetic AR demonstrations: raw vs processed vs every-K vs AWE.

    nice -n 5 .venv/bin/python bench/il.py --out /tmp/ardemo-il-bench --workers 2          # everything
    .venv/bin/python bench/il.py --out /tmp/ardemo-il-bench --report-only                 # tables + plots

Records 50 demonstrations per task with the synthetic demonstrator (default noise, through the
live CaptureSession, pick_place goals on the table), processes them with ``ardemo process``'s
``paper``, ``every-k`` and ``awe`` methods, turns the first 25 of each variant (the same 25
source demonstrations everywhere) into learning data (judge replay, 25 Hz), trains ``bc`` and
``bc-chunk`` with 3 seeds each and evaluates every policy on the same 50 fresh scenes per task
(evaluation seed 1000, never a training scene). Then a learning curve: the ``paper`` variant with
5/10/25/50 demonstrations. Results are cached per job under ``--out`` (a rerun resumes; delete a
file to redo it); ``--report-only`` prints the tables and writes the plots from the cache.
``--eval-seed S`` is the held-out check: the same trained runs evaluated on 50 other scenes
(results in ``results-eval<S>/``, tables only). The bench's own scenes were the tuning slice of
four rounds of learning work, so report a held-out seed beside them.

Prints success mean ± spread (min-max over the seeds) per task, variant and policy, the ratio
of each variant's success to raw's (the baseline, measured in this same run), and the training
time per policy. Plots: ``docs/img/il_variants.png``, ``docs/img/il_curve.png`` (``--plots``).

``--push-style line`` records the push demonstrations with ``PushTask(push_style="line")`` (one
leg along the block->goal line) instead of the default face-on legs; use its own ``--out`` (the
folder remembers its style and refuses the other). The evaluation scenes do not depend on the
style. ``--tasks push --eval-episodes 30`` narrows a run while choosing settings.

``--re-aim`` records the push demonstrations with the closed-loop demonstrator
(``ardemo.demonstrator.reaim``: it watches the block in a replay of what it has recorded and
re-aims after every leg) and ``--perturb P`` makes the first leg of a fraction P of them
deliberately imprecise (DART-style); the same 25 scenes and seeds. The folder remembers this too
(use its own ``--out``); each demonstration's legs, corrections and residuals go to
``OUT/reaim-push.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

TASKS = ("reach3", "push", "pick_place")
VARIANTS = ("raw", "paper", "every-k", "awe")
POLICIES = ("bc", "bc-chunk")
EXTRA_POLICIES = ("bc-gmm", "bc-gmm-ee", "bc-gmm-ee-mirror", "bc-gmm-ee-d4", "bc-gmm-ee-d4-e200", "bc-gmm-ee-c4", "bc-gmm-ee-deep", "bc-gmm-joints", "bc-chunk-ee")
"""Policies run only when asked (``--policies bc,bc-chunk,bc-gmm``); their rows join the tables."""
VARIANT_POLICIES: dict[str, tuple[str, dict, dict]] = {
    "bc-gmm-ee": ("bc-gmm", {"action_space": "ee", "inputs": "relative"}, {}),
    "bc-gmm-ee-mirror": ("bc-gmm", {"action_space": "ee", "inputs": "relative"}, {"mirror": True}),
    "bc-gmm-ee-d4": ("bc-gmm", {"action_space": "ee", "inputs": "relative"}, {"symmetry": "d4"}),
    "bc-gmm-ee-d4-e200": ("bc-gmm", {"action_space": "ee", "inputs": "relative"}, {"symmetry": "d4", "epochs": 200}),
    "bc-gmm-ee-c4": ("bc-gmm", {"action_space": "ee", "inputs": "relative"}, {"symmetry": "c4"}),
    "bc-gmm-ee-deep": ("bc-gmm", {"action_space": "ee", "inputs": "relative", "hidden": (256, 256, 256)}, {}),
    "bc-gmm-joints": ("bc-gmm", {"action_space": "joints", "inputs": "all"}, {}),
    "bc-chunk-ee": ("bc-chunk", {"action_space": "ee", "inputs": "relative"}, {}),
}
"""Bench names for a policy kind with explicit settings: name -> (kind, PolicyConfig overrides,
TrainConfig overrides). ``bc-gmm-ee``: grip-point targets with IK in the runner and
translation-invariant inputs (bc-gmm's default since the third round; docs/learning.md,
"Object-centric Cartesian actions"), ``-mirror`` with mirror-image copies, ``-d4`` / ``-c4`` with
the images under the square's symmetry group / its rotations (``TrainConfig.symmetry``,
"Symmetry augmentation"; ``-d4-e200`` with 200 epochs, a named setting's own epochs win over
``--epochs``), ``-deep`` with three
hidden layers of 256; ``bc-gmm-joints``: the second round's joint targets on the whole
observation (the rows named ``bc-gmm`` in caches made before the third round); ``bc-chunk-ee``:
bc-chunk with bc-gmm's new action space and inputs."""


def policy_settings(name: str, policy_kw: dict | None = None, train_kw: dict | None = None):
    """The ``(PolicyConfig, TrainConfig)`` the bench trains ``name`` (a kind or a
    :data:`VARIANT_POLICIES` name) with; ``policy_kw`` / ``train_kw`` override its settings."""
    from ardemo.learn.policy import PolicyConfig
    from ardemo.learn.train import TrainConfig

    kind, pol, train = VARIANT_POLICIES.get(name, (name, {}, {}))
    return PolicyConfig.for_kind(kind, **{**pol, **(policy_kw or {})}), TrainConfig(**{**train, **(train_kw or {})})


SEEDS = (0, 1, 2)
N_DEMOS = 25
CURVE = (5, 10, 25, 50)
EVAL_EPISODES = 50
EVAL_SEED = 1000
VARIANTS_BY_PRIORITY = ("paper", "raw", "every-k", "awe")


def demonstrator_style(push_style: str, re_aim: bool, perturb: float, watch: str = "raw", perturb_legs: int = 1, ranges: str = "") -> str:
    """The name a folder's push demonstrations are remembered by: the plan style, plus
    ``+re-aim-pP`` for the closed-loop demonstrator with perturbed fraction P (``-legsN`` when
    the first N legs are perturbed, ``-watch-paper`` when it watched the processed replay,
    ``-rRANGES`` for other perturbation ranges)."""
    if not re_aim:
        return push_style
    return (push_style + f"+re-aim-p{perturb:g}" + (f"-legs{perturb_legs}" if perturb_legs != 1 else "") + ("" if watch == "raw" else f"-watch-{watch}")
            + (f"-r{ranges}" if ranges else ""))


def _pair(text: str) -> tuple[float, float]:
    """``LO,HI`` (m) -> (LO, HI)."""
    lo, hi = (float(x) for x in text.split(","))
    return lo, hi


def check_push_style(out: Path, push_style: str) -> None:
    """Remember the folder's push style (:func:`demonstrator_style`) on first use; SystemExit if
    it was built with another."""
    marker = out / "push_style"
    if marker.exists() and marker.read_text().strip() != push_style:
        raise SystemExit(f"{out} holds {marker.read_text().strip()!r} push demonstrations; use another --out for {push_style!r}.")
    if not marker.exists() and (out / "raw").exists() and push_style != "faces":
        raise SystemExit(f"{out} holds push demonstrations of the default style; use another --out for {push_style!r}.")
    out.mkdir(parents=True, exist_ok=True)
    marker.write_text(push_style + "\n")


def prepare_datasets(out: Path, n_max: int, tasks=TASKS, push_style: str = "faces", reaim=None, watch: str = "raw") -> None:
    """Raw demonstrations (``n_max`` per task) and the processed variants; what exists is kept,
    what is missing (more demonstrations, another task) is synthesized and processed. ``reaim``:
    a ``ReaimConfig`` for the closed-loop push demonstrator (push only); ``watch``: what it
    watches, the replay of the ``raw`` recording (a person watching the robot) or of its
    ``paper``-processed version (what the learner will be given)."""
    from ardemo.demonstrator.record import synthesize_dataset
    from ardemo.dataset import Dataset
    from ardemo.processing import process_dataset
    from ardemo.sim.observe import BlockObserver
    from ardemo.tasks import PushTask

    raw = Dataset.open_or_create(out / "raw")
    for task in tasks:
        have = len(raw.ids(task=task))
        if have and not _order_file(out, task).exists():  # a cache from before the list
            _order_file(out, task).write_text("".join(i + "\n" for i in source_ids(out, task, have)))
        if have < n_max:
            demonstrator_task = PushTask(push_style=push_style) if task == "push" else task
            closed_loop = reaim is not None and task == "push"
            log = open(out / f"reaim-{task}.jsonl", "a") if closed_loop else None

            def note(result, log=log) -> None:
                log.write(json.dumps({"scene": result.demo.scene["block_pos"].tolist(), **result.summary()}) + "\n")
                log.flush()

            with BlockObserver() as observer:
                from ardemo.processing.methods import process_episode

                def watched(ep, times, observer=observer):
                    return observer(ep if watch == "raw" else process_episode(ep, watch), times)

                ids = synthesize_dataset(raw, demonstrator_task, n_max - have, seed=0, start_index=have, reaim=reaim if closed_loop else None,
                                         observe=watched if closed_loop else None, on_reaim=note if closed_loop else None)
            if log is not None:
                log.close()
            with open(_order_file(out, task), "a") as f:
                f.writelines(i + "\n" for i in ids)
    for m in VARIANTS[1:]:
        dst = Dataset.open_or_create(out / m)
        done = {r.parent for r in dst.catalog()}
        todo = [i for i in raw.ids() if i not in done]  # demonstrations synthesized since the variant was made
        if todo:
            process_dataset(raw, dst, m, ids=todo)


def _order_file(out: Path, task: str) -> Path:
    """Where :func:`prepare_datasets` lists ``task``'s raw episode ids in synthesis order."""
    return out / f"order-{task}.txt"


def source_ids(out: Path, task: str, n: int) -> list[str]:
    """The first ``n`` raw demonstrations of ``task`` in synthesis order (the demonstrator's index).

    The order comes from the list :func:`prepare_datasets` writes: episodes carry their creation
    time only to the second and several are synthesized per second, so sorting by it would pick a
    different first ``n`` on every machine. Caches made before the list existed fall back to that
    sort (creation time, then id).
    """
    from ardemo.dataset import Dataset

    order = _order_file(out, task)
    if order.exists():
        return order.read_text().split()[:n]
    raw = Dataset.open(out / "raw")
    rows = sorted(raw.catalog(task=task), key=lambda r: (r.created, r.id))
    return [r.id for r in rows[:n]]


def learning_data(out: Path, variant: str, task: str, n: int):
    """(episodes, drops) of the first ``n`` source demos of ``task`` in ``variant``, cached."""
    from ardemo.dataset import Dataset
    from ardemo.learn import build_learning_data

    cache = out / "learn" / f"{variant}-{task}-{n}.pkl"
    if cache.exists():
        return pickle.loads(cache.read_bytes())
    bigger = sorted((int(p.stem.rsplit("-", 1)[1]), p) for p in (out / "learn").glob(f"{variant}-{task}-*.pkl")) if (out / "learn").exists() else []
    src = source_ids(out, task, n)
    for m, p in bigger:
        if m >= n:  # a prefix of a bigger build
            eps, drops = pickle.loads(p.read_bytes())
            keep = set(src)
            return [e for e in eps if (e.parent or e.id) in keep], [d for d in drops if d.id in keep or _parent(out, variant, d.id) in keep]
    ds = Dataset.open(out / variant)
    if variant == "raw":
        ids = src
    else:
        by_parent = {r.parent: r.id for r in ds.catalog(task=task)}
        ids = [by_parent[s] for s in src]
    eps, drops = build_learning_data(ds, ids)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_bytes(pickle.dumps((eps, drops)))
    return eps, drops


def _parent(out: Path, variant: str, eid: str) -> str:
    if variant == "raw":
        return eid
    from ardemo.dataset import Dataset

    return Dataset.open(out / variant).load(eid).meta.parent or eid


def job_key(variant: str, task: str, policy: str, seed: int, n: int) -> str:
    return f"{variant}-{task}-{policy}-s{seed}-n{n}"


def results_dir(out: Path, eval_seed: int = EVAL_SEED) -> Path:
    """Where the results evaluated on ``eval_seed``'s scenes go: ``results/`` for the bench's own
    scenes, ``results-eval<seed>/`` for others (held-out checks of the same trained runs)."""
    return out / ("results" if eval_seed == EVAL_SEED else f"results-eval{eval_seed}")


def run_job(out: str, variant: str, task: str, policy: str, seed: int, n: int, epochs: int, eval_episodes: int = EVAL_EPISODES,
            eval_seed: int = EVAL_SEED) -> dict:
    """Train one policy (or reuse its trained run under runs/<key>) and evaluate it on
    ``eval_seed``'s scenes; the result dict is also written to ``results_dir(out, eval_seed)/<key>.json``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from ardemo.learn.evaluate import evaluate, success_rate
    from ardemo.learn.train import train_episodes

    outp = Path(out)
    key = job_key(variant, task, policy, seed, n)
    eps, drops = learning_data(outp, variant, task, n)
    res_dir = results_dir(outp, eval_seed)
    res_dir.mkdir(parents=True, exist_ok=True)
    if not eps:  # every replay failed: nothing to train on, a finding of its own
        res = {"key": key, "variant": variant, "task": task, "policy": policy, "seed": seed, "n_demos": n, "epochs": epochs,
               "train_episodes": 0, "dropped": len(drops), "success": None, "reasons": sorted({d.reason for d in drops})[:3]}
        (res_dir / f"{key}.json").write_text(json.dumps(res))
        return res
    run = outp / "runs" / key
    own = VARIANT_POLICIES.get(policy, ("", {}, {}))[2]  # a named setting's own epochs win over --epochs
    pol_cfg, train_cfg = policy_settings(policy, train_kw={"seed": seed, **({} if "epochs" in own else {"epochs": epochs})})
    trained = results_dir(outp) / f"{key}.json"
    if eval_seed != EVAL_SEED and (run / f"{task}.pt").exists() and trained.exists():
        # a held-out check: the run trained for the bench's own scenes, evaluated elsewhere
        done = json.loads(trained.read_text())
        train_info = {k: done.get(k) for k in ("epochs", "samples", "final_loss", "train_s", "train_step_s")}
    else:
        t0 = time.perf_counter()
        reports = train_episodes(eps, run, pol_cfg, train_cfg,
                                 config={"bench": key, "ids": [e.id for e in eps]})
        train_info = {"epochs": train_cfg.epochs, "samples": reports[0].samples, "final_loss": reports[0].final_loss,
                      "train_s": time.perf_counter() - t0, "train_step_s": reports[0].seconds}
    t0 = time.perf_counter()
    rows = evaluate(run, task, episodes=eval_episodes, seed=eval_seed)
    eval_s = time.perf_counter() - t0
    res = {
        "key": key, "variant": variant, "task": task, "policy": policy, "seed": seed, "n_demos": n, **train_info,
        "train_episodes": len(eps), "dropped": len(drops), "eval_s": eval_s, "eval_episodes": eval_episodes, "eval_seed": eval_seed,
        "success": success_rate(rows), "final_distance_mean": float(np.mean([r.final_distance for r in rows])), "rows": [r.to_dict() for r in rows],
    }
    (res_dir / f"{key}.json").write_text(json.dumps(res))
    return res


def all_jobs(grid_seeds=SEEDS, policies=POLICIES, tasks=TASKS) -> list[tuple[str, str, str, int, int]]:
    """In priority order, so that a run cut short still holds whole comparisons: the headline
    rows first (paper, every policy, every seed), then raw (the baseline), every-K and AWE
    likewise, then the learning curve (the last policy first: bc-chunk, then bc)."""
    jobs = []
    for variant in VARIANTS_BY_PRIORITY:
        for seed in grid_seeds:
            jobs += [(variant, t, policy, seed, N_DEMOS) for policy in policies[::-1] for t in tasks]
    for policy in policies[::-1]:
        for seed in grid_seeds:
            jobs += [("paper", t, policy, seed, n) for n in CURVE if n != N_DEMOS for t in tasks]
    return jobs


def load_results(out: Path, eval_seed: int = EVAL_SEED) -> list[dict]:
    d = results_dir(out, eval_seed)
    return [json.loads(p.read_text()) for p in sorted(d.glob("*.json"))] if d.exists() else []


def _stats(vals: list[float]) -> str:
    if not vals:
        return "-"
    return f"{100 * np.mean(vals):.0f} % ({100 * min(vals):.0f}-{100 * max(vals):.0f}, n={len(vals)})"


def _train_cpu_s(out: Path, key: str) -> float | None:
    """CPU seconds of the training loop of one job (its run's train_log.json; None for runs
    that predate the field). Unlike wall time it hardly depends on the machine's load."""
    try:
        return float(json.loads((out / "runs" / key / "train_log.json").read_text())[0]["cpu_seconds"])
    except (OSError, ValueError, KeyError, IndexError):
        return None


def _markdown(table) -> str:
    """A rich Table as a Markdown table (for docs/learning.md)."""
    head = [str(c.header) for c in table.columns]
    cols = [list(c.cells) for c in table.columns]
    lines = [f"**{table.title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i in range(len(cols[0]) if cols else 0):
        lines.append("| " + " | ".join(str(c[i]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def report(out: Path, plots: Path | None, markdown: Path | None = None, eval_seed: int = EVAL_SEED) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=200)
    every = load_results(out, eval_seed)
    scenes = f"{EVAL_EPISODES} eval scenes" + ("" if eval_seed == EVAL_SEED else f" of eval seed {eval_seed} (held out)")
    res = [r for r in every if r["success"] is not None]  # trained and evaluated
    no_data = {(r["variant"], r["task"], r["n_demos"]) for r in every if r["success"] is None}
    grid = [r for r in res if r["n_demos"] == N_DEMOS]
    policies = _shown_policies(res)

    def sel(rs, **kw):
        return [r for r in rs if all(r[k] == v for k, v in kw.items())]

    table = Table(title=f"closed-loop success, {N_DEMOS} demonstrations per task, {scenes}, mean (min-max over seeds)")
    table.add_column("task")
    table.add_column("policy")
    for v in VARIANTS:
        table.add_column(v, justify="right")
    table.add_column("paper / raw", justify="right")
    for task in TASKS:
        for pol in policies:
            cells = []
            means = {}
            for v in VARIANTS:
                vals = [r["success"] for r in sel(grid, task=task, policy=pol, variant=v)]
                means[v] = np.mean(vals) if vals else None
                cells.append(_stats(vals) if vals or (v, task, N_DEMOS) not in no_data else "no data: every replay failed")
            ratio = "-" if not means["raw"] or means["paper"] is None else f"{means['paper'] / means['raw']:.2f}x"
            table.add_row(task, pol, *cells, ratio)
    console.print(table)

    t2 = Table(title=f"learning curve: paper (processed) demonstrations, {scenes}")
    t2.add_column("task")
    t2.add_column("policy")
    for n in CURVE:
        t2.add_column(f"{n} demos", justify="right")
    for task in TASKS:
        for pol in policies:
            t2.add_row(task, pol, *[_stats([r["success"] for r in sel(res, task=task, policy=pol, variant="paper", n_demos=n)]) for n in CURVE])
    console.print(t2)

    t3 = Table(title="cost per policy (this shared 2-core machine, one torch thread)")
    for c in ("task", "policy", "samples (25 demos)", "train s (median)", "train CPU s (median)", "eval s / 50 episodes (median)", "mean steps"):
        t3.add_column(c, justify="left" if c in ("task", "policy") else "right")
    for task in TASKS:
        for pol in policies:
            rs = sel(grid, task=task, policy=pol)
            if rs:
                cpu = [c for c in (_train_cpu_s(out, r["key"]) for r in rs) if c is not None]
                t3.add_row(task, pol, f"{np.median([r['samples'] for r in rs]):.0f}", f"{np.median([r['train_step_s'] for r in rs]):.1f}",
                           f"{np.median(cpu):.1f}" if cpu else "-",
                           f"{np.median([r['eval_s'] for r in rs]):.1f}", f"{np.mean([np.mean([x['steps'] for x in r['rows']]) for r in rs]):.0f}")
    console.print(t3)
    console.print(f"{len(every)} jobs done of {len(all_jobs())}")
    if markdown is not None:
        markdown.write_text("\n".join(_markdown(t) for t in (table, t2, t3)) + f"\n{len(every)} of {len(all_jobs())} jobs done.\n")
        console.print(f"markdown tables: {markdown}")
    if plots is not None and res:
        _plots(res, plots)


def _shown_policies(res: list[dict]) -> list[str]:
    """The grid's policies, then any extra policy that has results."""
    return list(POLICIES) + [p for p in EXTRA_POLICIES if any(r["policy"] == p for r in res)]


def _plots(res: list[dict], folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(TASKS), figsize=(13, 3.8), sharey=True)
    colours = {"raw": "#888888", "paper": "#d95f02", "every-k": "#1b9e77", "awe": "#7570b3"}
    width = 0.2
    policies = _shown_policies(res)
    for ax, task in zip(axes, TASKS):
        for j, v in enumerate(VARIANTS):
            for i, pol in enumerate(policies):
                vals = [r["success"] for r in res if r["task"] == task and r["policy"] == pol and r["variant"] == v and r["n_demos"] == N_DEMOS]
                if not vals:
                    continue
                x = i + (j - 1.5) * width
                ax.bar(x, 100 * np.mean(vals), width, color=colours[v], label=v if i == 0 else None)
                ax.errorbar(x, 100 * np.mean(vals), yerr=[[100 * (np.mean(vals) - min(vals))], [100 * (max(vals) - np.mean(vals))]], color="k", capsize=2, lw=1)
        ax.set_xticks(range(len(policies)), policies)
        ax.set_title(task)
        ax.set_ylim(0, 105)
        ax.axhline(90 if task != "pick_place" else 80, color="k", ls=":", lw=0.8)
    axes[0].set_ylabel(f"success % ({EVAL_EPISODES} fresh scenes)")
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle(f"BC from {N_DEMOS} synthetic AR demonstrations per task (bars: mean over seeds, whiskers: min-max; dotted: goal)")
    fig.tight_layout()
    fig.savefig(folder / "il_variants.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(TASKS), figsize=(13, 3.5), sharey=True)
    for ax, task in zip(axes, TASKS):
        for pol, ls in zip(policies, ("-", "--", "-.")):
            xs, ms, lo, hi = [], [], [], []
            for n in CURVE:
                vals = [r["success"] for r in res if r["task"] == task and r["policy"] == pol and r["variant"] == "paper" and r["n_demos"] == n]
                if vals:
                    xs.append(n)
                    ms.append(100 * np.mean(vals))
                    lo.append(100 * min(vals))
                    hi.append(100 * max(vals))
            if xs:
                ax.plot(xs, ms, ls, marker="o", label=pol)
                ax.fill_between(xs, lo, hi, alpha=0.2)
        ax.set_xscale("log")
        ax.minorticks_off()  # only the curve's demonstration counts as ticks
        ax.set_xticks(CURVE, [str(c) for c in CURVE])
        ax.set_xlabel("processed demonstrations")
        ax.set_title(task)
        ax.set_ylim(0, 105)
    axes[0].set_ylabel("success %")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(folder / "il_curve.png", dpi=120)
    plt.close(fig)
    print(f"plots: {folder / 'il_variants.png'}, {folder / 'il_curve.png'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-il-bench"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--data-only", action="store_true", help="prepare datasets and learning data, train nothing")
    ap.add_argument("--policies", default=",".join(POLICIES), help=f"comma list of policies to run, of {', '.join(POLICIES + EXTRA_POLICIES)}")
    ap.add_argument("--only", default="", help="comma list of job-key substrings to run (e.g. paper-reach3)")
    ap.add_argument("--plots", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "img")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the tables as Markdown here")
    ap.add_argument("--push-style", choices=("faces", "line"), default="faces", help="the push demonstrator's plan (see PushTask)")
    ap.add_argument("--re-aim", action="store_true", help="push: the closed-loop (re-aiming) demonstrator")
    ap.add_argument("--perturb", type=float, default=0.0, help="with --re-aim: fraction of push demonstrations whose first leg is perturbed")
    ap.add_argument("--perturb-legs", type=int, default=1, help="with --perturb: perturb each of the first N legs (re-aimed ones too), not only the first")
    ap.add_argument("--perturb-lateral", default="", metavar="LO,HI", help="with --perturb: |sideways offset| range, m (default 0.01,0.025)")
    ap.add_argument("--perturb-stop", default="", metavar="LO,HI", help="with --perturb: stop short (-) / long (+) range, m (default -0.05,0.03)")
    ap.add_argument("--watch", choices=("raw", "paper"), default="raw", help="with --re-aim: replay the raw recording or its paper-processed version to see the block")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma list of tasks to prepare and run")
    ap.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES, help="evaluation scenes per policy (the first N of the 50)")
    ap.add_argument("--eval-seed", type=int, default=EVAL_SEED,
                    help=f"seed of the evaluation scenes (default {EVAL_SEED}, the bench's own); another seed is a held-out check: trained runs are reused, "
                         "results go to results-eval<seed>/ and the tables and plots are of those")
    args = ap.parse_args()
    out = args.out
    tasks = tuple(t for t in args.tasks.split(",") if t)
    if set(tasks) - set(TASKS):
        ap.error(f"unknown tasks {', '.join(sorted(set(tasks) - set(TASKS)))}; choose from {', '.join(TASKS)}.")
    if not args.report_only:
        if args.perturb and not args.re_aim:
            ap.error("--perturb needs --re-aim (the open-loop demonstrator would not correct it).")
        if args.watch != "raw" and not args.re_aim:
            ap.error("--watch needs --re-aim.")
        check_push_style(out, demonstrator_style(args.push_style, args.re_aim, args.perturb, args.watch, args.perturb_legs,
                                               "_".join(x for x in (args.perturb_lateral, args.perturb_stop) if x)))
        reaim = None
        if args.re_aim:
            from ardemo.demonstrator import Perturbation, ReaimConfig

            ranges = {k: _pair(v) for k, v in (("lateral_range_m", args.perturb_lateral), ("stop_range_m", args.perturb_stop)) if v}
            reaim = ReaimConfig(perturbation=Perturbation(fraction=args.perturb, legs=args.perturb_legs, **ranges))
        t0 = time.perf_counter()
        prepare_datasets(out, max(CURVE), tasks, args.push_style, reaim, args.watch)
        for task in tasks:  # the curve's biggest set first: the smaller ones are its prefixes
            learning_data(out, "paper", task, max(CURVE))
        for v in VARIANTS:
            for task in tasks:
                learning_data(out, v, task, N_DEMOS)
        print(f"data ready ({time.perf_counter() - t0:.0f} s)", flush=True)
        if not args.data_only:
            done = {r["key"] for r in load_results(out, args.eval_seed)}
            policies = tuple(p for p in args.policies.split(",") if p)
            unknown = set(policies) - set(POLICIES + EXTRA_POLICIES)
            if unknown:
                ap.error(f"unknown policies {', '.join(sorted(unknown))}; choose from {', '.join(POLICIES + EXTRA_POLICIES)}.")
            jobs = [j for j in all_jobs(policies=policies, tasks=tasks) if job_key(*j) not in done]
            if args.only:
                jobs = [j for j in jobs if any(s in job_key(*j) for s in args.only.split(",") if s)]  # "" would match every key
            t0 = time.perf_counter()
            with ProcessPoolExecutor(max_workers=args.workers) as pool:
                futs = {pool.submit(run_job, str(out), *j, args.epochs, args.eval_episodes, args.eval_seed): j for j in jobs}
                for k, f in enumerate(as_completed(futs), 1):
                    r = f.result()
                    if r["success"] is None:
                        print(f"[{k}/{len(jobs)} {time.perf_counter() - t0:.0f} s] {r['key']}: no data, all {r['dropped']} replays failed", flush=True)
                        continue
                    print(f"[{k}/{len(jobs)} {time.perf_counter() - t0:.0f} s] {r['key']}: success {100 * r['success']:.0f} %, "
                          f"train {r['train_s']:.1f} s, eval {r['eval_s']:.1f} s", flush=True)
    report(out, args.plots if args.eval_seed == EVAL_SEED else None, args.markdown, args.eval_seed)  # the docs' plots are of the bench's scenes


if __name__ == "__main__":
    sys.exit(main())
