"""Learning-side commands of ``dexcraft``: train and eval."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import check_output_dir
from learning.device import check_amp, resolve_device


def cmd_train(args: argparse.Namespace) -> int:
    import torch

    from learning.train.run import train_level

    check_output_dir(args.out)
    device = resolve_device(args.device)
    check_amp(args.amp, device)
    torch.set_num_threads(args.threads)
    overrides = {"scene_points": args.scene_points, "object_share": args.object_share,
                 "goal_noise": args.goal_noise, "goal_rotation_noise_deg": args.goal_rotation_noise,
                 "goal_noise_min_stage": args.goal_noise_stage,
                 "mask_unused_slots": True if args.mask_unused_slots else None}
    summary = train_level(args.task, args.demos, args.out, args.level, method=args.method, preset=args.config,
                          steps=args.steps, batch_size=args.batch_size, seed=args.seed, progress=not args.json,
                          overrides=overrides, init_from=_init_from(args), device=device, amp=args.amp,
                          num_demos=args.num_demos)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"trained {args.level} level of {args.task} to step {summary['step']} in {args.out} "
              f"(final loss {summary['final_loss']:.4g}, {summary['samples_per_s']} samples/s)")
    return 0


def _init_from(args: argparse.Namespace) -> dict[str, str] | None:
    """``--init-from RUN [--transfer T] [--normalizer N]`` as the keyword arguments of ``initialise_from``."""
    from learning.init_options import DEFAULT_NORMALIZER

    if args.init_from is None:
        if args.transfer or args.normalizer:
            raise DexcraftError("--transfer and --normalizer apply only with --init-from RUN")
        return None
    init = {"run": args.init_from, "normalizer": args.normalizer or DEFAULT_NORMALIZER}
    if args.transfer:  # else the level's own default (hp_graspxl's is encoder)
        init["transfer"] = args.transfer
    return init


def _demo_seeds(demos: str) -> set[int]:
    from dexcraft_pb.demos.dataset import DemoDataset

    return {int(s) for s in DemoDataset(demos).meta["seeds"]}


def cmd_eval(args: argparse.Namespace) -> int:
    from learning.checkpoints import checkpoint_path, file_digest, has_checkpoint
    from learning.eval.rollout import evaluate
    from learning.policies.registry import DEFAULT_METHOD, ActOptions, get_method

    run = Path(args.run)
    device = resolve_device(args.device)
    # an oracle run gets its own default folder, so it never overwrites the policy's own evaluation
    out = Path(args.out) if args.out else run / f"eval_{args.task}{'_oracle' if args.oracle else ''}"
    check_output_dir(out)
    if args.oracle and args.method not in (DEFAULT_METHOD, "oracle"):
        raise DexcraftError(f"--oracle replaces the high level with demo sub-goals; it does not apply to "
                            f"--method {args.method}")
    method = get_method("oracle" if args.oracle else args.method)
    for level in method.needed_levels():
        if not has_checkpoint(run / level):
            raise DexcraftError(f"{run}: no trained {level} level (expected {checkpoint_path(run / level)})")
    if args.execute_steps is not None and "low" in method.levels:
        n_action = method.levels["low"].from_run(run / "low", task=args.task).config.network.n_action_steps
        if args.execute_steps > n_action:
            raise DexcraftError(f"--execute-steps {args.execute_steps}: the low level executes at most "
                                f"n_action = {n_action} actions per chunk")
    options = ActOptions(seed=args.seed, subgoal_filter=args.subgoal_filter, subgoal_mode=args.subgoal == "mode",
                         execute_steps=args.execute_steps, demos=args.oracle, oracle_rule=args.oracle_rule,
                         device=str(device))
    factory = method.actor(str(run), args.task, options)
    # the oracle follows the demo recorded from each seed: seeds its expert did not solve have none
    only_seeds = _demo_seeds(args.oracle) if args.oracle else None
    if args.ray is not None:  # the workers may not see the run: its levels travel with the tasks
        from dexcraft_pb.cluster import ray_module
        from learning.eval.ray_eval import ShippedRun

        ray_module(args.ray)  # before the evaluation folder is made: no cluster is one line and no folder

        factory = ShippedRun(method.name, str(run), args.task, options)
    info = evaluate(args.task, factory, args.episodes, seed=args.seed, workers=args.workers, out_dir=out,
                    n_videos=args.videos, obs_mode=method.obs_mode, max_episode_steps=args.max_steps,
                    batch_envs=args.batch_envs, progress=not args.json, only_seeds=only_seeds, ray=args.ray,
                    meta={"run": str(run), "method": method.name,
                          # which weights: a resumed evaluation of a retrained run starts over
                          "checkpoints": {level: file_digest(checkpoint_path(run / level))
                                          for level in method.needed_levels()},
                          "subgoal_filter": args.subgoal_filter,
                          "subgoal": args.subgoal, "oracle": args.oracle, "execute_steps": args.execute_steps,
                          **({"oracle_rule": args.oracle_rule} if args.oracle else {})})
    agg = info["aggregated"]
    if args.json:
        skipped = {"skipped_seeds": info["skipped_seeds"]} if "skipped_seeds" in info else {}
        print(json.dumps({"task": args.task, "eval_info": str(out / "eval_info.json"), **agg, **skipped}))
    else:
        lo, hi = agg["ci95"]
        rates = agg["stage_rates"]
        print(f"{args.task}: success {agg['pc_success']:.1f}% (95% CI {lo:.1f}-{hi:.1f}) over {agg['n_episodes']} "
              f"episodes; grasp {rates['grasp']:.0%}, held {rates['held']:.0%}, align {rates['align']:.0%}, "
              f"trigger {rates['trigger']:.0%} "
              f"-> {out / 'eval_info.json'}")
        if agg["median_closest_position_error"] is not None:
            print(f"  grasped episodes: the tool came within {100 * agg['median_closest_position_error']:.1f} cm and "
                  f"{agg['median_closest_rotation_error_deg']:.0f} deg of the goal (medians)")
        if info.get("skipped_seeds"):
            print(f"  {info['skipped_seeds']} seeds have no demo in {args.oracle} (the expert failed there): "
                  "not evaluated")
    return 0


def cmd_eval_subgoals(args: argparse.Namespace) -> int:
    import torch

    from learning.checkpoints import checkpoint_path, has_checkpoint
    from learning.data.demos import open_demos
    from learning.data.keys import HIGH_FRAME_KEYS
    from learning.eval.subgoal_error import subgoal_errors
    from learning.policies.dense_gmm import SubgoalPolicy

    torch.set_num_threads(args.threads)
    run = Path(args.run)
    if not has_checkpoint(run / "high"):
        raise DexcraftError(f"{run}: no trained high level (expected {checkpoint_path(run / 'high')})")
    policy = SubgoalPolicy.from_run(run / "high", task=args.task)
    dataset = open_demos(args.demos, args.task, required_keys=HIGH_FRAME_KEYS)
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

    device = resolve_device(args.device)
    figures = bench_policy(args.config, repeats=args.repeats, method=args.method, device=device)
    if args.json:
        print(json.dumps(figures))
    else:
        high = f"high level {figures['high_ms']} ms, " if "high_ms" in figures else ""
        print(f"{args.method} ({args.config}): {high}low level (DDIM 10) {figures['low_ms']} ms, "
              f"chunk of {figures['actions_per_chunk']} actions {figures['chunk_ms']} ms on one core"
              + ("" if device.type == "cpu" else f" and {device}"))
    return 0


def cmd_bench_train(args: argparse.Namespace) -> int:
    from learning.bench import bench_train

    device = resolve_device(args.device)
    figures = bench_train(args.config, low_batch_size=args.batch_size, high_batch_size=args.high_batch_size,
                          threads=args.threads, method=args.method, device=device, amp=args.amp)
    if args.json:
        print(json.dumps(figures))
    else:
        high = (f", high level {figures['high_samples_per_s']} samples/s (batch {figures['high_batch_size']})"
                if "high_samples_per_s" in figures else "")
        print(f"{args.method} ({args.config}): low level {figures['low_samples_per_s']} samples/s "
              f"(batch {figures['batch_size']}){high}, {args.threads} thread(s), {device}"
              + ("" if args.amp == "off" else f", amp {args.amp}"))
    return 0


def cmd_bench_eval(args: argparse.Namespace) -> int:
    from learning.bench_eval import bench_eval
    from learning.policies.registry import DEFAULT_METHOD

    if args.run is None and args.method != DEFAULT_METHOD:
        raise DexcraftError("--method applies to a given --run; without one the bench builds an hp_scratch run")
    figures = bench_eval(args.task, args.run, args.method, args.episodes, args.max_steps, args.batch_envs,
                         args.workers)
    if args.json:
        print(json.dumps(figures))
    else:
        for s in figures["settings"]:
            print(f"{args.task}: --batch-envs {s['batch_envs']}: {s['episodes_per_min']} episodes/min by the clock, "
                  f"{s['cpu_episodes_per_min']} per CPU minute ({s['env_steps_per_s']} env steps/s, "
                  f"{args.workers} worker(s))")
        print(f"speed-up {figures['speedup']}x by the clock, {figures['cpu_speedup']}x by CPU time")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from learning.report.cells import read_cells
    from learning.report.tables import table1_markdown, write_report

    cells, skipped = read_cells(args.experiments)
    out = Path(args.out) if args.out else Path(args.experiments) / "report"
    report = write_report(cells, skipped, out)
    if args.json:
        print(json.dumps({"out": str(out), "cells": report["cells"], "averages": report["averages"],
                          "skipped": skipped}))
        return 0
    print(table1_markdown(cells), end="")
    for note in skipped:
        print(f"skipped {note}")
    print(f"{len(cells)} cells from {sum(c.episodes for c in cells)} episodes -> {out}/table1.md, table1.csv, "
          f"stages.md, report.json, success_*.png")
    return 0
