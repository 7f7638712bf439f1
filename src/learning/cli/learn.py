"""Learning-side commands of ``dexcraft``: train and eval."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dexcraft_pb.errors import DexcraftError

# The laptop training budget per level, one core and a 100-demo set: low about 60 min (~315 samples/s), high about
# 80 min (~54 samples/s). Pliers, 100 episodes: 4% success at 3000 / 2500 steps, 22% at 9000 / 8000, 30% at
# 18000 / 8000 (the low level's loss was still falling at 9000) and 40% at 18000 / 16000, where the high level's
# held-out sub-goal error drops (spray bottle align stage 6.1 -> 4.7 cm; `dexcraft eval-subgoals`).
DEFAULT_STEPS = {"low": 18000, "high": 16000}
DEFAULT_BATCH = {"low": 64, "high": 16}


def cmd_train(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    if args.level == "low":
        from learning.train.low_level import train_low_level

        summary = train_low_level(args.task, args.demos, args.out, preset=args.config,
                                  steps=args.steps or DEFAULT_STEPS["low"],
                                  batch_size=args.batch_size or DEFAULT_BATCH["low"], seed=args.seed,
                                  progress=not args.json, goal_noise=args.goal_noise,
                                  goal_rotation_noise_deg=args.goal_rotation_noise,
                                  goal_noise_min_stage=args.goal_noise_stage, scene_points=args.scene_points,
                                  object_share=args.object_share)
    else:
        from learning.train.high_level import train_high_level

        summary = train_high_level(args.task, args.demos, args.out, preset=args.config,
                                   steps=args.steps or DEFAULT_STEPS["high"],
                                   batch_size=args.batch_size or DEFAULT_BATCH["high"], seed=args.seed,
                                   progress=not args.json, scene_points=args.scene_points,
                                   object_share=args.object_share)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"trained {args.level} level of {args.task} to step {summary['step']} in {args.out} "
              f"(final loss {summary['final_loss']:.4g}, {summary['samples_per_s']} samples/s)")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from learning.eval.rollout import evaluate
    from learning.policies.hierarchical import HierarchicalFactory

    run = Path(args.run)
    for level in ("low",) + (() if args.oracle else ("high",)):
        if not (run / level / "checkpoints" / "last.pt").is_file():
            raise DexcraftError(f"{run}: no trained {level} level (expected {run / level}/checkpoints/last.pt)")
    if args.execute_steps is not None:
        from learning.train.low_level import load_low_level

        n_action = load_low_level(run / "low", task=args.task).config.network.n_action_steps
        if args.execute_steps > n_action:
            raise DexcraftError(f"--execute-steps {args.execute_steps}: the low level executes at most "
                                f"n_action = {n_action} actions per chunk")
    factory = HierarchicalFactory(str(run), args.task, subgoal_filter=args.subgoal_filter,
                                  oracle_demos=args.oracle, seed=args.seed, subgoal_mode=args.subgoal == "mode",
                                  execute_steps=args.execute_steps)
    # an oracle run gets its own default folder, so it never overwrites the policy's own evaluation
    out = Path(args.out) if args.out else run / f"eval_{args.task}{'_oracle' if args.oracle else ''}"
    info = evaluate(args.task, factory, args.episodes, seed=args.seed, workers=args.workers, out_dir=out,
                    n_videos=args.videos, obs_mode="pointcloud", max_episode_steps=args.max_steps,
                    meta={"run": str(run), "subgoal_filter": args.subgoal_filter, "subgoal": args.subgoal,
                          "oracle": args.oracle, "execute_steps": args.execute_steps})
    agg = info["aggregated"]
    if args.json:
        print(json.dumps({"task": args.task, "eval_info": str(out / "eval_info.json"), **agg}))
    else:
        lo, hi = agg["ci95"]
        rates = agg["stage_rates"]
        print(f"{args.task}: success {agg['pc_success']:.1f}% (95% CI {lo:.1f}-{hi:.1f}) over {agg['n_episodes']} "
              f"episodes; grasp {rates['grasp']:.0%}, align {rates['align']:.0%}, trigger {rates['trigger']:.0%} "
              f"-> {out / 'eval_info.json'}")
        if agg["median_closest_position_error"] is not None:
            print(f"  grasped episodes: the tool came within {100 * agg['median_closest_position_error']:.1f} cm and "
                  f"{agg['median_closest_rotation_error_deg']:.0f} deg of the goal (medians)")
    return 0


def cmd_eval_subgoals(args: argparse.Namespace) -> int:
    import torch

    from learning.eval.subgoal_error import subgoal_errors
    from learning.train.high_level import HIGH_KEYS, load_high_level
    from learning.train.low_level import open_demos

    torch.set_num_threads(args.threads)
    run = Path(args.run)
    if not (run / "high" / "checkpoints" / "last.pt").is_file():
        raise DexcraftError(f"{run}: no trained high level (expected {run / 'high'}/checkpoints/last.pt)")
    policy = load_high_level(run / "high", task=args.task)
    dataset = open_demos(args.demos, args.task, required_keys=HIGH_KEYS)
    figures = subgoal_errors(policy, dataset, stride=args.stride, mode=args.subgoal == "mode", seed=args.seed)
    if args.json:
        print(json.dumps({"task": args.task, "run": str(run), "demos": str(args.demos), **figures}))
        return 0
    kind = "most likely" if args.subgoal == "mode" else "sampled"
    print(f"{args.task}: {kind} sub-goals on {figures['n_frames']} frames of {args.demos} "
          f"(every {args.stride}th), mean keypoint / centroid error:")
    for name, row in (("all", figures["all"]), *figures["stages"].items()):
        if row["n"]:
            print(f"  {name:8s} {100 * row['keypoint_m']:5.2f} cm / {100 * row['centroid_m']:5.2f} cm  "
                  f"({row['n']} frames)")
    return 0


def cmd_bench_policy(args: argparse.Namespace) -> int:
    from learning.bench import bench_policy

    figures = bench_policy(args.config, repeats=args.repeats)
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"{args.config}: high level {figures['high_ms']} ms, low level (DDIM 10) {figures['low_ms']} ms, "
              f"chunk of {figures['actions_per_chunk']} actions {figures['chunk_ms']} ms on one core")
    return 0


def cmd_bench_train(args: argparse.Namespace) -> int:
    from learning.bench import bench_train

    low_batch = args.batch_size or DEFAULT_BATCH["low"]
    high_batch = args.high_batch_size or DEFAULT_BATCH["high"]
    figures = bench_train(args.config, low_batch_size=low_batch, high_batch_size=high_batch, threads=args.threads)
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"{args.config}: low level {figures['low_samples_per_s']} samples/s (batch {low_batch}), "
              f"high level {figures['high_samples_per_s']} samples/s (batch {high_batch}), {args.threads} thread(s)")
    return 0
