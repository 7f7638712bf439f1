"""``dexcraft``: one command line over the simulation (dexcraft_pb) and learning packages.

Every sub-command parses its flags and calls one library function. Bad input — an unknown name, a bad flag, a
wrong shape, a bad file — prints one line ``dexcraft: error: ...`` to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from dexcraft_pb.errors import DexcraftError

# The six DexCraft tasks (their simulation arrives with dexcraft_pb.tasks).
TASK_NAMES = ("spray_bottle", "lighter", "dispenser", "pliers", "stapler", "pen")


class CliError(DexcraftError):
    """A usage error found by the parser."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2, with no usage dump."""

    def error(self, message: str) -> NoReturn:
        raise CliError(f"{self.prog}: {message}")


def _print_json_last(payload: dict[str, Any]) -> None:
    print(json.dumps(payload, sort_keys=False))


def cmd_robots_info(args: argparse.Namespace) -> int:
    from dexcraft_pb.robots.info import robots_info

    info = robots_info()
    if not args.json:
        print("LEAP joint order (URDF names, action order):", " ".join(info["leap_joint_order"]))
        print("Shadow joint order:", " ".join(info["shadow_joint_order"]))
        print("LEAP -> Shadow slots:", info["leap_to_shadow_slots"])
        print("LEAP keypoint links:", ", ".join(info["keypoints"]["leap"]))
        print("Shadow keypoint links:", ", ".join(info["keypoints"]["shadow"]))
        print("Actions:", info["action_layout"]["leap"], "|", info["action_layout"]["shadow"])
    else:
        _print_json_last(info)
    return 0


def cmd_bench_robot(args: argparse.Namespace) -> int:
    from dexcraft_pb.benchmarks import bench_robot

    figures = bench_robot(batch=args.batch, repeats=args.repeats, control_steps=args.steps)
    if not args.json:
        print(f"FK, {figures['batch']} configurations x 16 keypoints: LEAP {figures['fk_leap_ms']} ms, "
              f"xArm6+LEAP {figures['fk_arm_leap_ms']} ms, Shadow {figures['fk_shadow_ms']} ms")
        print(f"PyBullet xArm6+LEAP: {figures['steps_per_s_hold']} physics steps/s holding still, "
              f"{figures['steps_per_s_grasp']} closing on a fixed cylinder "
              f"({figures['control_steps_per_s_hold']} / {figures['control_steps_per_s_grasp']} control steps/s)")
    else:
        _print_json_last(figures)
    return 0


def cmd_quickstart(args: argparse.Namespace) -> int:
    from dexcraft_pb.robots.showcase import robot_showcase

    start = time.perf_counter()
    out = Path(args.out)
    print("dexcraft quickstart: the pipeline that exists so far is robots -> kinematics summary -> picture.")
    print(f"(task '{args.task}' is recorded; task simulation, demos, training and evaluation are not built yet)")
    summary = robot_showcase(out)
    arm, shadow = summary["xarm6_leap"], summary["shadow_floating"]
    print(f"xArm6 + LEAP: {arm['dof']} joints; TCP (palm_lower) at rest: {arm['tcp_rest_pose_xyz_xyzw']}; "
          f"16 keypoints FK vs simulator max error {arm['keypoint_fk_vs_sim_max_err_m']:.2e} m")
    print(f"Floating Shadow: {shadow['dof']} joints; root pose: {shadow['root_pose_xyz_xyzw']}; "
          f"16 keypoints FK vs simulator max error {shadow['keypoint_fk_vs_sim_max_err_m']:.2e} m")
    print(f"wrote {summary['image']} and {out / 'kinematics.json'} in {time.perf_counter() - start:.1f} s")
    return 0


def _task_name(value: str) -> str:
    if value not in TASK_NAMES:
        raise argparse.ArgumentTypeError(f"unknown task {value!r}; tasks: {', '.join(TASK_NAMES)}")
    return value


def build_parser() -> Parser:
    parser = Parser(prog="dexcraft", description=__doc__.split("\n\n")[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    quick = sub.add_parser("quickstart", help="run the main job on embedded defaults",
                           description="Run the furthest pipeline that exists, on embedded defaults.")
    quick.add_argument("--task", type=_task_name, default="spray_bottle", help="one of: " + ", ".join(TASK_NAMES))
    quick.add_argument("--out", default="dexcraft_quickstart", help="output folder (default: %(default)s)")
    quick.set_defaults(func=cmd_quickstart)

    robots = sub.add_parser("robots", help="robot conventions").add_subparsers(
        dest="robots_command", required=True, metavar="ROBOTS_COMMAND", parser_class=Parser)
    info = robots.add_parser("info", help="joint orders, adapter slots, keypoint links, limits")
    info.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    info.set_defaults(func=cmd_robots_info)

    bench = sub.add_parser("bench", help="benchmarks (figures, never CI assertions)").add_subparsers(
        dest="bench_command", required=True, metavar="BENCH", parser_class=Parser)
    robot = bench.add_parser("robot", help="keypoint FK and PyBullet steps/s of the xArm6 + LEAP")
    robot.add_argument("--batch", type=int, default=1000, help="FK batch size (default: %(default)s)")
    robot.add_argument("--repeats", type=int, default=20, help="timed FK repeats (median; default %(default)s)")
    robot.add_argument("--steps", type=int, default=100, help="control steps per physics run (default %(default)s)")
    robot.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    robot.set_defaults(func=cmd_bench_robot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("RL_WARNINGS", "0")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        func: Callable[[argparse.Namespace], int] = args.func
        return func(args)
    except DexcraftError as err:
        print(f"dexcraft: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dexcraft: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
