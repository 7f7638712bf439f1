"""Simulation-side commands of ``dexcraft``: robots, tasks, experts, the viewer and their benchmarks."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import check_output_dir, check_output_file


def print_json_last(payload: dict[str, Any]) -> None:
    print(json.dumps(payload))


def cmd_robots_info(args: argparse.Namespace) -> int:
    from dexcraft_pb.robots.info import robots_info

    info = robots_info()
    if args.json:
        print_json_last(info)
        return 0
    print("LEAP joint order (URDF names, action order):", " ".join(info["leap_joint_order"]))
    print("Shadow joint order:", " ".join(info["shadow_joint_order"]))
    print("LEAP -> Shadow slots:", info["leap_to_shadow_slots"])
    print("LEAP keypoint links:", ", ".join(info["keypoints"]["leap"]))
    print("Shadow keypoint links:", ", ".join(info["keypoints"]["shadow"]))
    print("Actions:", info["action_layout"]["leap"], "|", info["action_layout"]["shadow"])
    return 0


def cmd_bench_robot(args: argparse.Namespace) -> int:
    from dexcraft_pb.benchmarks import bench_robot

    figures = bench_robot(batch=args.batch, repeats=args.repeats, control_steps=args.steps)
    if args.json:
        print_json_last(figures)
        return 0
    print(f"FK, {figures['batch']} configurations x 16 keypoints: LEAP {figures['fk_leap_ms']} ms, "
          f"xArm6+LEAP {figures['fk_arm_leap_ms']} ms, Shadow {figures['fk_shadow_ms']} ms")
    print(f"PyBullet xArm6+LEAP: {figures['steps_per_s_hold']} physics steps/s holding still, "
          f"{figures['steps_per_s_grasp']} closing on a fixed cylinder "
          f"({figures['control_steps_per_s_hold']} / {figures['control_steps_per_s_grasp']} control steps/s)")
    return 0


def cmd_bench_env(args: argparse.Namespace) -> int:
    import torch

    from dexcraft_pb.benchmarks import bench_env

    torch.set_num_threads(1)  # the figure is per core
    figures = bench_env(args.task, args.obs, steps=args.steps, repeats=args.repeats)
    if args.json:
        print_json_last(figures)
        return 0
    print(f"{args.task} ({args.obs}): {figures['steps_per_s']} control steps/s on one core "
          f"({figures['real_time_factor']}x real time at 20 Hz)")
    return 0


def cmd_tasks(args: argparse.Namespace) -> int:
    from dexcraft_pb.registration import REGISTRY, task_names

    for name in task_names():
        entry = REGISTRY.entry(name)
        doc = sys.modules[entry.cls.__module__].__doc__ or entry.cls.__doc__ or ""
        summary = doc.strip().splitlines()[0] if doc.strip() else ""
        print(f"{name:13s} {entry.max_episode_steps:4d} steps  {summary}")
    return 0


def record_expert_gif(task: str, seed: int, path: Path, every: int = 2) -> dict[str, Any]:
    """Run one expert episode and save a GIF of it (a frame every ``every`` steps and the last state)."""
    from dexcraft_pb.episodes import FrameRecorder
    from dexcraft_pb.experts import expert_for
    from dexcraft_pb.experts.runner import run_expert_episode
    from dexcraft_pb.registration import make
    from dexcraft_pb.sim.video import write_gif

    video = FrameRecorder(every=every, last=True)
    with make(task) as env:
        result = run_expert_episode(env, expert_for(task)(env), seed, [video])
    write_gif(video.frames, path)
    return result


def cmd_expert(args: argparse.Namespace) -> int:
    from dexcraft_pb.experts.runner import run_expert
    from dexcraft_pb.registration import task_names

    if args.task not in task_names():
        raise DexcraftError(f"unknown task {args.task!r}; tasks: {', '.join(task_names())}")
    if args.episodes < 1:
        raise DexcraftError("--episodes must be at least 1")
    if args.out:
        check_output_dir(args.out)
    if args.video:
        check_output_file(args.video)
    stats = run_expert(args.task, args.episodes, seed=args.seed, progress=not args.json)
    if args.video:
        record_expert_gif(args.task, args.seed, Path(args.video))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        from dexcraft_pb.io import write_atomic

        write_atomic(out / f"expert_{args.task}.json", json.dumps(stats, indent=2) + "\n")
    summary = {k: v for k, v in stats.items() if k != "per_episode"}
    if args.json:
        print_json_last(summary)
        return 0
    rates = stats["stage_rates"]
    print(f"{args.task}: success {stats['success_rate']:.0%} over {args.episodes} episodes "
          f"(seeds {args.seed}..{args.seed + args.episodes - 1}); grasp {rates['grasp']:.0%}, "
          f"held {rates['held']:.0%}, align {rates['align']:.0%}, trigger {rates['trigger']:.0%}; mean length "
          f"{stats['mean_length']:.0f} steps")
    if stats["failure_reasons"]:
        print("failures:", ", ".join(f"{k} {v}" for k, v in sorted(stats["failure_reasons"].items())))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    import time

    from dexcraft_pb.registration import make

    if not os.environ.get("DISPLAY"):
        raise DexcraftError("dexcraft view opens the PyBullet window and needs a display (DISPLAY is not set)")
    env = make(args.task, gui=True)
    env.reset(seed=args.seed)
    print(f"viewing {args.task} (seed {args.seed}); close the window or press Ctrl-C to quit")
    try:
        while env.client.isConnected():
            env.step(np.zeros(22))
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        env.close()
    return 0


def cmd_demos_collect(args: argparse.Namespace) -> int:
    from dexcraft_pb.demos.collect import collect_expert_demos

    if args.source != "expert":
        raise DexcraftError("only --source expert is available for collect; use `dexcraft demos teleop` for a person")
    from dexcraft_pb.demos.collect import first_demo_bytes

    check_output_dir(args.out, first_demo_bytes(args.task, args.obs))
    summary = collect_expert_demos(args.task, args.num, args.out, seed=args.seed, obs_mode=args.obs,
                                   progress=not args.json)
    if args.json:
        print_json_last(summary)
    else:
        print(f"{summary['num_trajectories']} {args.task} demos in {summary['out']} "
              f"({summary['attempted']} episodes tried)")
    return 0


def cmd_demos_reobserve(args: argparse.Namespace) -> int:
    from dexcraft_pb.demos.collect import first_demo_bytes, reobserve_demos

    check_output_dir(args.out, first_demo_bytes(obs_mode=args.obs, like=args.source))
    summary = reobserve_demos(args.source, args.out, obs_mode=args.obs, progress=not args.json)
    if args.json:
        print_json_last(summary)
    else:
        print(f"{summary['num_trajectories']} {summary['task']} demos re-observed ({args.obs}) in {summary['out']}")
    return 0


def cmd_demos_relabel(args: argparse.Namespace) -> int:
    from dexcraft_pb.demos.dataset import relabel_subgoals

    check_output_dir(args.path)
    changed = relabel_subgoals(args.path, args.rule)
    if args.json:
        print_json_last({"path": str(args.path), "changed_trajectories": changed, "subgoals": args.rule})
    else:
        print(f"{args.path}: sub-goal labels ({args.rule}) rewritten in {changed} trajectories")
    return 0


def cmd_demos_inspect(args: argparse.Namespace) -> int:
    from dexcraft_pb.demos.inspect import inspect_dataset

    summary = inspect_dataset(args.path)
    if args.json:
        print_json_last(summary)
        return 0
    print(f"{summary['root']}: {summary['num_trajectories']} {summary['task']} trajectories ({summary['source']}, "
          f"{summary['obs_mode']}), {summary['num_steps']} steps, mean length {summary['mean_length']:.0f}, "
          f"success {summary['success_rate']:.0%}")
    stages = summary["mean_stage_steps"]
    print(f"mean steps per stage: grasp {stages['grasp']:.0f}, align {stages['align']:.0f}, "
          f"trigger {stages['trigger']:.0f}; {summary['bytes_per_trajectory'] / 1e6:.2f} MB per trajectory")
    if "generation_success_rate" in summary:
        print(f"generation success rate {summary['generation_success_rate']:.0%} "
              f"({summary['attempted_episodes']} episodes tried)")
    return 0


def cmd_demos_augment(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from dexcraft_pb.demos.collect import first_demo_bytes
    from dexcraft_pb.demos.mimicgen import augment
    from dexcraft_pb.demos.mimicgen_config import scheme_config

    check_output_dir(args.out, first_demo_bytes(args.task, like=args.sources))
    config = replace(scheme_config(args.scheme), interpolation_steps=args.interpolation_steps)
    if args.ray is not None:  # connect before anything is written: no cluster is one line and no folder
        from dexcraft_pb.cluster import ray_module

        ray_module(args.ray)
    try:
        summary = augment(args.task, args.sources, args.num, args.out, seed=args.seed, config=config,
                          progress=not args.json, workers=args.workers, ray_address=args.ray)
    except ValueError as err:
        raise DexcraftError(str(err)) from None
    if args.json:
        print_json_last(summary)
    else:
        print(f"{summary['num_trajectories']} generated {args.task} demos ({summary['scheme']} scheme) in "
              f"{summary['out']}: generation success {summary['generation_success_rate']:.0%} of "
              f"{summary['attempted']} attempts; failures {summary['failure_reasons']}")
    return 0


def cmd_demos_teleop(args: argparse.Namespace) -> int:
    from dexcraft_pb.demos.collect import first_demo_bytes
    from dexcraft_pb.demos.teleop import run_teleop

    check_output_dir(args.out, first_demo_bytes(args.task, "pointcloud"))
    summary = run_teleop(args.task, args.out, seed=args.seed)
    print(f"saved {summary['saved']} episodes; {summary['num_trajectories']} in {summary['out']}")
    return 0
