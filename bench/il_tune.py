"""Try one policy setting on the bench's data: train, evaluate on the first N evaluation scenes.

    .venv/bin/python bench/il_tune.py --out DIR --task pick_place --policy bc-gmm --set lift_flag_m=0.05
    .venv/bin/python bench/il_tune.py --out DIR --task reach3 --set epochs=200 --name reach3-e200

How bc-gmm's settings were chosen (docs/learning.md): one training seed (0), the paper (Algorithm 1)
variant, 25 demonstrations, and only the **first** ``--episodes`` (30) of the bench's 50
evaluation scenes (evaluation seed 1000), so that the final 3-seed x 50-scene figures of
``bench/il.py`` are not only the scenes the settings were picked on. ``--set`` takes
``PolicyConfig`` fields (``modes``, ``chunk``, ``execution``, ``lift_flag_m`` ...) and
``TrainConfig`` fields (``epochs``, ``joint_noise``, ``gripper_lead`` ...) as ``key=value``;
everything else is the policy's default. Reads the learning data that ``bench/il.py`` cached
under ``--out`` (builds it if missing); writes the run to ``--out/tune/<name>`` and a result
row to ``--out/tune/<name>.json``; prints the success rate and the failed episodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import il  # noqa: E402  (bench/il.py: the learning data cache and the evaluation seed)


def _value(text: str):
    """``key=value``'s value: JSON where it parses (numbers, lists, true/false), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ardemo-il-bench"))
    ap.add_argument("--task", required=True, choices=il.TASKS)
    ap.add_argument("--variant", default="paper", choices=il.VARIANTS)
    ap.add_argument("--policy", default="bc-gmm", choices=il.POLICIES + il.EXTRA_POLICIES)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--name", default="")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from ardemo.learn.evaluate import evaluate, success_rate
    from ardemo.learn.policy import PolicyConfig
    from ardemo.learn.train import TrainConfig, train_episodes

    pol_fields = {f.name for f in dataclasses.fields(PolicyConfig)}
    train_fields = {f.name for f in dataclasses.fields(TrainConfig)}
    pol_kw, train_kw = {}, {"seed": args.seed}
    for item in args.set:
        key, _, text = item.partition("=")
        if key in pol_fields:
            pol_kw[key] = _value(text)
        elif key in train_fields:
            train_kw[key] = _value(text)
        else:
            ap.error(f"{key!r} is neither a PolicyConfig nor a TrainConfig field.")
    name = args.name or "-".join([args.variant, args.task, args.policy, f"s{args.seed}"] + [s.replace("=", "") for s in args.set])
    eps, _ = il.learning_data(args.out, args.variant, args.task, il.N_DEMOS)
    run = args.out / "tune" / name
    policy, train = il.policy_settings(args.policy, pol_kw, train_kw)
    t0 = time.perf_counter()
    rep = train_episodes(eps, run, policy, train, config={"bench": name, "ids": [e.id for e in eps]})[0]
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    rows = evaluate(run, args.task, episodes=args.episodes, seed=il.EVAL_SEED)
    eval_s = time.perf_counter() - t0
    res = {"name": name, "task": args.task, "variant": args.variant, "policy": policy.to_dict(), "train": dataclasses.asdict(train),
           "episodes": args.episodes, "success": success_rate(rows), "failed": [r.episode for r in rows if not r.success],
           "train_cpu_s": rep.cpu_seconds, "train_s": train_s, "eval_s": eval_s, "rows": [r.to_dict() for r in rows]}
    (args.out / "tune" / f"{name}.json").write_text(json.dumps(res))
    print(f"{name}: success {100 * res['success']:.0f} % of {args.episodes} (failed {res['failed']}), "
          f"train {rep.cpu_seconds:.1f} CPU s, eval {eval_s:.0f} s; run: {run}")


if __name__ == "__main__":
    main()
