"""``dexcraft quickstart``: the furthest pipeline that exists, on embedded defaults.

Stages today: (1) load both robots, check keypoint FK against the simulator, write ``robots.png``; (2) run the
task's scripted expert for a few seeded episodes, report success and stage rates, write ``expert.gif``.
Demonstration collection, training and evaluation join as they land; the command says so.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from dexcraft_pb.sim.urdf import write_atomic


def cmd_quickstart(args: argparse.Namespace) -> int:
    from dexcraft_pb.experts import expert_for
    from dexcraft_pb.experts.runner import run_expert
    from dexcraft_pb.robots.showcase import robot_showcase
    from learning.cli.sim import record_expert_gif

    start = time.perf_counter()
    out = Path(args.out)
    print(f"dexcraft quickstart ({args.task}): robots -> scripted expert episodes -> report.")
    print("Not built yet, so not run: demonstration datasets, policy training and policy evaluation.")
    summary = robot_showcase(out)
    arm, shadow = summary["xarm6_leap"], summary["shadow_floating"]
    print(f"[1/2] xArm6 + LEAP: {arm['dof']} joints, keypoint FK vs simulator {arm['keypoint_fk_vs_sim_max_err_m']:.1e}"
          f" m; floating Shadow: {shadow['dof']} joints, {shadow['keypoint_fk_vs_sim_max_err_m']:.1e} m "
          f"-> {summary['image']}")
    try:
        expert_for(args.task)
    except ImportError:
        print(f"[2/2] no scripted expert for {args.task} yet: the expert stage is skipped.")
        write_atomic(out / "report.json", json.dumps({"task": args.task, "robots": summary}, indent=2) + "\n")
        return 0
    stats = run_expert(args.task, args.episodes, seed=0, progress=True)
    gif = out / "expert.gif"
    record_expert_gif(args.task, 0, gif)
    rates = stats["stage_rates"]
    print(f"[2/2] expert on {args.task}: success {stats['success_rate']:.0%} over {args.episodes} episodes "
          f"(grasp {rates['grasp']:.0%}, align {rates['align']:.0%}, trigger {rates['trigger']:.0%}) -> {gif}")
    report = {"task": args.task, "robots": summary, "expert": {k: v for k, v in stats.items() if k != "per_episode"},
              "wall_time_s": round(time.perf_counter() - start, 1)}
    write_atomic(out / "report.json", json.dumps(report, indent=2) + "\n")
    print(f"report: {out / 'report.json'} ({report['wall_time_s']} s)")
    return 0
