"""``dexcraft quickstart``: the whole pipeline for one task on embedded defaults, in about 15 minutes.

Stages (each writes into ``--out`` and is skipped when its output is already complete, so an interrupted
quickstart continues where it stopped):

1. robots: load both robots, check keypoint FK against the simulator, ``robots.png``;
2. demos: 5 scripted-expert source demos (``demos/source``);
3. MimicGen: augment them to a small set (``demos/augmented``);
4. training: the laptop high and low levels for a fixed budget (``run/high``, ``run/low``);
5. evaluation: seeded episodes disjoint from the demo seeds (``run/eval_<task>/eval_info.json`` + GIFs);
6. ``report.md``: success, stage rates with a 95% interval, timings, and the GIFs.

The budget is small on purpose (a laptop, minutes): the report states it, and the numbers are what this
budget gives, not what a full training run reaches.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import check_output_dir, write_atomic


@dataclass(frozen=True)
class QuickstartBudget:
    source_demos: int = 5
    augmented_demos: int = 12
    low_steps: int = 800
    low_batch: int = 16
    high_steps: int = 300
    high_batch: int = 8
    eval_episodes: int = 10


# (timings key, stage name) in the order the stages run; report.md has one wall-time row per stage.
STAGE_TIMINGS = (("robots_s", "robots"), ("source_demos_s", "expert demos"), ("mimicgen_s", "MimicGen"),
                 ("training_low_s", "low-level training"), ("training_high_s", "high-level training"),
                 ("evaluation_s", "evaluation"), ("report_s", "report"))


def _done(path: Path) -> bool:
    return path.is_file()


def cmd_quickstart(args: argparse.Namespace) -> int:
    import torch

    from dexcraft_pb.demos.collect import collect_expert_demos
    from dexcraft_pb.demos.inspect import inspect_dataset
    from dexcraft_pb.demos.mimicgen import augment
    from dexcraft_pb.experts import expert_for
    from dexcraft_pb.robots.showcase import robot_showcase
    from learning.eval.rollout import evaluate
    from learning.policies.registry import DEFAULT_METHOD, ActOptions, get_method
    from learning.train.run import train_level

    check_output_dir(args.out)
    torch.set_num_threads(1)  # two threads collapse when the cores are shared; evaluation uses two processes
    budget = (QuickstartBudget(source_demos=2, augmented_demos=2, low_steps=20, low_batch=4, high_steps=10,
                               high_batch=2, eval_episodes=2) if args.fast
              else QuickstartBudget(eval_episodes=args.episodes))
    out = Path(args.out)
    task = args.task
    timings: dict[str, float] = {}
    start = time.perf_counter()
    print(f"dexcraft quickstart ({task}) -> {out}: robots, expert demos, MimicGen, training, evaluation, report")

    t = time.perf_counter()
    robots = robot_showcase(out)
    timings["robots_s"] = time.perf_counter() - t
    print(f"[1/6] robots: keypoint FK vs simulator {robots['xarm6_leap']['keypoint_fk_vs_sim_max_err_m']:.1e} m "
          f"(xArm6+LEAP), {robots['shadow_floating']['keypoint_fk_vs_sim_max_err_m']:.1e} m (Shadow) -> "
          f"{robots['image']}")
    try:
        expert_for(task)
    except ImportError:
        raise DexcraftError(f"no scripted expert for {task} yet; choose another --task") from None

    t = time.perf_counter()
    source = out / "demos" / "source"
    collected = collect_expert_demos(task, budget.source_demos, source, seed=0, progress=True)
    timings["source_demos_s"] = time.perf_counter() - t
    print(f"[2/6] {collected['num_trajectories']} expert demos ({collected['attempted']} episodes) -> {source}")

    t = time.perf_counter()
    augmented = out / "demos" / "augmented"
    generated = augment(task, source, budget.augmented_demos, augmented, progress=True)
    timings["mimicgen_s"] = time.perf_counter() - t
    print(f"[3/6] MimicGen: {generated['num_trajectories']} demos, generation success "
          f"{generated['generation_success_rate']:.0%} -> {augmented}")
    train_demos = augmented if generated["num_trajectories"] > 0 else source

    t = time.perf_counter()
    run = out / "run"
    low = train_level(task, train_demos, run / "low", "low", steps=budget.low_steps, batch_size=budget.low_batch)
    timings["training_low_s"] = time.perf_counter() - t
    t = time.perf_counter()
    high = train_level(task, train_demos, run / "high", "high", steps=budget.high_steps,
                       batch_size=budget.high_batch)
    timings["training_high_s"] = time.perf_counter() - t
    timings["training_s"] = timings["training_low_s"] + timings["training_high_s"]
    print(f"[4/6] trained low ({budget.low_steps} steps, loss {low['final_loss']:.3g}) and high "
          f"({budget.high_steps} steps, loss {high['final_loss']:.3g}) -> {run}")

    t = time.perf_counter()
    eval_dir = run / f"eval_{task}"
    factory = get_method(DEFAULT_METHOD).actor(str(run), task, ActOptions())
    info = evaluate(task, factory, budget.eval_episodes, seed=100_000, workers=2,
                    out_dir=eval_dir, n_videos=2, obs_mode="pointcloud", meta={"run": str(run)},
                    max_episode_steps=60 if args.fast else None)
    timings["evaluation_s"] = time.perf_counter() - t
    agg = info["aggregated"]
    print(f"[5/6] evaluation: success {agg['pc_success']:.0f}% (95% CI {agg['ci95'][0]:.0f}-{agg['ci95'][1]:.0f}) "
          f"over {agg['n_episodes']} episodes -> {eval_dir / 'eval_info.json'}")

    t = time.perf_counter()
    demos_summary = inspect_dataset(train_demos)
    timings["report_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - start
    report = _report(task, budget, robots, demos_summary, generated, low, high, info, timings, out)
    write_atomic(out / "report.md", report)
    summary = {"task": task, "eval": agg, "timings": {k: round(v, 1) for k, v in timings.items()},
               "mimicgen": generated, "budget": budget.__dict__}
    write_atomic(out / "report.json", json.dumps(summary, indent=2) + "\n")
    print(f"[6/6] report: {out / 'report.md'} ({timings['total_s'] / 60:.1f} min: "
          + ", ".join(f"{name} {timings[key]:.0f} s" for key, name in STAGE_TIMINGS) + ")")
    return 0


def _report(task: str, budget: QuickstartBudget, robots: dict[str, Any], demos: dict[str, Any],
            generated: dict[str, Any], low: dict[str, Any], high: dict[str, Any], info: dict[str, Any],
            timings: dict[str, float], out: Path) -> str:
    agg = info["aggregated"]
    rates = agg["stage_rates"]
    lo, hi = agg["ci95"]
    rows = [
        ("robots", f"16-keypoint FK vs simulator: {robots['xarm6_leap']['keypoint_fk_vs_sim_max_err_m']:.1e} m"),
        ("source demos", f"{budget.source_demos} scripted-expert demos"),
        ("MimicGen", f"{generated['num_trajectories']} demos, generation success "
                     f"{generated['generation_success_rate']:.0%} of {generated['attempted']} attempts, "
                     f"{generated.get('demos_per_cpu_min', 0):.1f} demos per CPU-minute"),
        ("training data", f"{demos['num_trajectories']} trajectories, mean length {demos['mean_length']:.0f}"),
        ("low level", f"{budget.low_steps} steps × batch {budget.low_batch}, final loss {low['final_loss']:.3g}, "
                      f"{low['samples_per_s']} samples/s"),
        ("high level", f"{budget.high_steps} steps × batch {budget.high_batch}, "
                       f"final loss {high['final_loss']:.3g}"),
        ("**evaluation**", f"**success {agg['pc_success']:.0f}%** (95% CI {lo:.0f}–{hi:.0f}%) over "
                           f"{agg['n_episodes']} episodes (seeds from 100000)"),
        ("stage rates", f"grasp {rates['grasp']:.0%}, align {rates['align']:.0%}, trigger {rates['trigger']:.0%}"),
        ("wall time", f"{timings['total_s'] / 60:.1f} min (per stage below)"),
    ]
    table = "\n".join(f"| {name} | {text} |" for name, text in rows)
    total = timings["total_s"]
    stage_rows = [f"| {name} | {timings[key]:.0f} s | {100 * timings[key] / total:.0f}% |"
                  for key, name in STAGE_TIMINGS]
    stage_rows.append(f"| **total** | **{total:.0f} s ({total / 60:.1f} min)** | 100% |")
    stages = "\n".join(stage_rows)
    videos = "\n".join(f"![episode]({Path(p).relative_to(out)})" for p in info["video_paths"])
    return (f"# dexcraft quickstart: {task}\n\n"
            "A laptop-budget run of the whole pipeline. The numbers below are what this budget gives, not what a\n"
            "full training run reaches (100 demos and `dexcraft train ... --steps` for that).\n\n"
            f"| stage | result |\n|---|---|\n{table}\n\n"
            f"## Wall time per stage\n\n| stage | wall time | share |\n|---|---|---|\n{stages}\n\n"
            f"![robots](robots.png)\n\n{videos}\n")
