"""``dexcraft``: one command line over the simulation (dexcraft_pb) and learning packages.

Every sub-command parses its flags and calls one library function. Bad input — an unknown name, a bad flag, a
wrong shape, a bad file — prints one line ``dexcraft: error: ...`` to stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from typing import NoReturn

from dexcraft_pb.demos.subgoals import DEFAULT_SUBGOAL_RULE, SUBGOAL_RULES
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import STAGE_NAMES, Stage
from learning.cli import learn, sim
from learning.cli.argtypes import TASK_NAMES, count, non_negative, positive, scene_points, seed, share, task_name
from learning.cli.quickstart import cmd_quickstart
from learning.device import add_device_flags
from learning.policies.registry import DEFAULT_METHOD, method_names


class CliError(DexcraftError):
    """A usage error found by the parser."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2, with no usage dump."""

    def error(self, message: str) -> NoReturn:
        raise CliError(f"{self.prog}: {message}")


def _json_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _add_init_flags(train: argparse.ArgumentParser) -> None:
    """``dexcraft train`` flags of methods whose low level starts from a pretraining run (hp_pretrain)."""
    from learning.init_options import NORMALIZERS, TRANSFERS

    train.add_argument("--init-from", metavar="RUN", help="low level: start from this pretraining run's weights "
                                                          "(dexcraft pretrain --out)")
    train.add_argument("--transfer", choices=TRANSFERS,
                       help="with --init-from: full loads encoder and diffusion decoder, encoder only the "
                            "observation encoder (the decoder re-initialised); default full (hp_graspxl: encoder)")
    train.add_argument("--normalizer", choices=NORMALIZERS,
                       help="with --init-from: action/state normalisers refitted on the task demos or kept from "
                            "pretraining; default task")
    train.add_argument("--mask-unused-slots", action="store_true",
                       help="hp_pretrain low level: leave the 6 canonical action slots LEAP does not fill out of "
                            "the loss (default: all 28, as the paper)")


def build_parser() -> Parser:
    parser = Parser(prog="dexcraft", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    quick = sub.add_parser("quickstart", help="run the main job on embedded defaults (~4 min on 2 cores)",
                           description="The whole pipeline for one task on embedded defaults: robots, 5 expert "
                                       "demos, MimicGen, laptop training of both levels, evaluation, report.md. "
                                       "Rerunning continues an interrupted quickstart.")
    quick.add_argument("--task", type=task_name, default="spray_bottle", help="one of: " + ", ".join(TASK_NAMES))
    quick.add_argument("--out", default="dexcraft_quickstart", help="output folder (default: %(default)s)")
    quick.add_argument("--episodes", type=positive, default=10, help="evaluation episodes (default: %(default)s)")
    quick.add_argument("--fast", action="store_true", help="a tiny smoke-test budget (about a minute)")
    quick.set_defaults(func=cmd_quickstart)

    tasks = sub.add_parser("tasks", help="list the six tasks")
    tasks.set_defaults(func=sim.cmd_tasks)

    expert = sub.add_parser("expert", help="run a task's scripted expert over seeded episodes",
                            description="Run the scripted expert on seeds S..S+N-1 and report success and "
                                        "stage rates (grasp, align, trigger).")
    expert.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    expert.add_argument("--episodes", type=positive, default=20, help="episodes (default: %(default)s)")
    expert.add_argument("--seed", type=seed, default=0, help="first seed (default: %(default)s)")
    expert.add_argument("--out", help="folder for expert_<task>.json with every episode")
    expert.add_argument("--video", help="write a GIF of the first episode to this path")
    _json_flag(expert)
    expert.set_defaults(func=sim.cmd_expert)

    view = sub.add_parser("view", help="open a task in the PyBullet GUI (needs a display)")
    view.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    view.add_argument("--seed", type=seed, default=0)
    view.set_defaults(func=sim.cmd_view)

    demos = sub.add_parser("demos", help="demonstration datasets").add_subparsers(
        dest="demos_command", required=True, metavar="DEMOS_COMMAND", parser_class=Parser)
    collect = demos.add_parser("collect", help="collect successful demos into a dataset folder (resumable)")
    collect.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    collect.add_argument("--num", type=positive, required=True, help="successful trajectories to keep")
    collect.add_argument("--source", choices=("expert", "teleop"), default="expert", help="who acts")
    collect.add_argument("--out", required=True, help="dataset folder (reopened folders resume)")
    collect.add_argument("--seed", type=seed, default=0, help="first episode seed (default: %(default)s)")
    collect.add_argument("--obs", choices=("state", "pointcloud", "all"), default="pointcloud",
                         help="observation mode stored (default: %(default)s)")
    _json_flag(collect)
    collect.set_defaults(func=sim.cmd_demos_collect)
    from dexcraft_pb.demos.mimicgen_config import SCHEME_NAMES

    augment = demos.add_parser("augment", help="MimicGen: generate demos from source demos (resumable)",
                               description="Generate --num successful demos from a few source demos by MimicGen's "
                                           "object-centric re-targeting, each checked in the simulator. The folder "
                                           "records its scheme and first seed; a rerun resumes it with both.")
    augment.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    augment.add_argument("--sources", required=True, help="source dataset folder")
    augment.add_argument("--num", type=positive, required=True, help="successful demos to generate")
    augment.add_argument("--out", required=True, help="output dataset folder (reopened folders resume)")
    augment.add_argument("--seed", type=seed, default=10_000, help="first episode seed (default: %(default)s)")
    augment.add_argument("--interpolation-steps", type=positive, default=50,
                         help="steps between subtask segments (default: %(default)s, appendix A.3)")
    augment.add_argument("--scheme", choices=SCHEME_NAMES, default="port",
                         help="'port': this port's fixes (lift, in-hand correction, merged align+trigger, trigger "
                              "extension, commanded targets, nearest sources); 'paper': the plain MimicGen scheme. "
                              "Recorded in the folder's meta.json; resuming with the other is refused "
                              "(default: %(default)s)")
    augment.add_argument("--workers", type=positive, default=1,
                         help="worker processes for the attempts; the folder holds the same demos for any count "
                              "(default: %(default)s)")
    augment.add_argument("--ray", metavar="ADDRESS",
                         help="run the --workers attempts as Ray actors of the cluster at ADDRESS (or auto; the "
                              "'cluster' extra); the same demos as locally")
    _json_flag(augment)
    augment.set_defaults(func=sim.cmd_demos_augment)
    from dexcraft_pb.demos.teleop import KEYMAP_TEXT

    teleop = demos.add_parser("teleop", help="record demos at the keyboard in the PyBullet GUI",
                              formatter_class=argparse.RawDescriptionHelpFormatter,
                              description="Drive the robot with the keyboard; recorded episodes replay from "
                                          "their seed.", epilog="key map:\n" + KEYMAP_TEXT)
    teleop.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    teleop.add_argument("--out", required=True, help="dataset folder")
    teleop.add_argument("--seed", type=seed, default=0, help="first episode seed (default: %(default)s)")
    teleop.set_defaults(func=sim.cmd_demos_teleop)
    reobserve = demos.add_parser("reobserve", help="re-record a dataset's observations by replaying its actions",
                                 description="Replay every trajectory's actions from its seed and store what the "
                                             "cameras see now (the states must replay bitwise). Resumable.")
    reobserve.add_argument("source", help="dataset folder to replay")
    reobserve.add_argument("--out", required=True, help="output dataset folder (reopened folders resume)")
    reobserve.add_argument("--obs", choices=("state", "pointcloud", "rgb", "all"), default="pointcloud",
                           help="observation mode stored: rgb adds the two 128x128 camera images to the state "
                                "(the dp method's input), all adds them to the point cloud (default: %(default)s)")
    _json_flag(reobserve)
    reobserve.set_defaults(func=sim.cmd_demos_reobserve)
    inspect = demos.add_parser("inspect", help="counts, lengths, success, stage durations, sub-goal frames")
    inspect.add_argument("path", help="dataset folder")
    _json_flag(inspect)
    inspect.set_defaults(func=sim.cmd_demos_inspect)
    relabel = demos.add_parser("relabel", help="recompute a dataset's sub-goal labels (goal_hand_kp) in place",
                               description="Recompute every trajectory's goal_hand_kp under a sub-goal rule, "
                                           "from the stored keypoints, stages and tool and goal poses. Each file "
                                           "is replaced atomically; rerunning finishes a killed run.")
    relabel.add_argument("path", help="dataset folder")
    relabel.add_argument("--rule", choices=SUBGOAL_RULES, default=DEFAULT_SUBGOAL_RULE,
                         help="first-aligned: the aligning stage ends where the tool first enters the goal "
                              "tolerance (the task's stages); closest-approach: where the tool comes closest to "
                              "its goal pose (default: %(default)s)")
    _json_flag(relabel)
    relabel.set_defaults(func=sim.cmd_demos_relabel)

    train = sub.add_parser("train", help="train the high or low level on a demo dataset (resumable)",
                           description="Train one level of the hierarchical policy; rerunning the same command "
                                       "resumes from the last checkpoint.")
    train.add_argument("level", choices=("high", "low"), help="high: dense-GMM sub-goals; low: goal diffusion")
    train.add_argument("--method", choices=method_names(), default=DEFAULT_METHOD,
                       help="the method whose level to train (default: %(default)s)")
    train.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    train.add_argument("--demos", required=True, help="demo dataset folder")
    train.add_argument("--num-demos", type=positive, metavar="N",
                       help="train on the first N trajectories of --demos in stored order, so budgets cut from one "
                            "set are nested (default: all of them)")
    train.add_argument("--config", choices=("laptop", "paper"), default="laptop",
                       help="laptop: sized for 2 CPU cores; paper: the paper's hyperparameters")
    train.add_argument("--out", required=True, help="run folder (e.g. runs/pen/low)")
    train.add_argument("--steps", type=positive,
                       help="optimizer steps (default: the --config preset's; laptop 18000 low / 16000 high)")
    train.add_argument("--batch-size", type=positive,
                       help="samples per step (default: the --config preset's; laptop 64 low / 16 high)")
    train.add_argument("--goal-noise", type=non_negative, metavar="M",
                       help="low level: std of a random shift of the training sub-goal, m (default: 0)")
    train.add_argument("--goal-rotation-noise", type=non_negative, metavar="DEG",
                       help="low level: std of a random rotation of the training sub-goal, deg (default: 0)")
    train.add_argument("--goal-noise-stage", type=int, choices=tuple(int(s) for s in Stage),
                       help="low level: perturb only sub-goals of this stage and later ("
                            + ", ".join(f"{i} {name}" for i, name in enumerate(STAGE_NAMES)) + "; default: 0)")
    train.add_argument("--scene-points", type=scene_points, metavar="N",
                       help="scene points the policy sees per observation, a random subset of the cloud; 0: all "
                            "of it (default: the config's, laptop 512 high / 256 low, paper all)")
    train.add_argument("--object-share", type=share, metavar="F",
                       help="share of those scene points reserved for object points, so a small tool is not "
                            "lost among hand points (default: 0, a uniform subset)")
    train.add_argument("--seed", type=seed, default=0, help="seed of weights, batches and noise (default: %(default)s)")
    train.add_argument("--threads", type=positive, default=2, help="torch threads (default: %(default)s)")
    add_device_flags(train, amp=True)
    _add_init_flags(train)
    _json_flag(train)
    train.set_defaults(func=learn.cmd_train)

    evaluate = sub.add_parser("eval", help="evaluate a trained method on seeded episodes")
    evaluate.add_argument("--method", choices=method_names(), default=DEFAULT_METHOD,
                          help="the method the run was trained as (default: %(default)s)")
    evaluate.add_argument("--run", required=True, help="run folder holding the method's levels (high/ and low/)")
    evaluate.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    evaluate.add_argument("--episodes", type=positive, default=100, help="episodes (default: %(default)s)")
    evaluate.add_argument("--workers", type=positive, default=1,
                          help="worker processes, or Ray tasks with --ray (default: %(default)s)")
    evaluate.add_argument("--batch-envs", type=positive, default=8, metavar="N",
                          help="environments each worker steps together, planned in one policy call (the "
                               "networks always see N rows, so a seed's result depends on N but never on the "
                               "other episodes or the worker count; 1: one by one) (default: %(default)s)")
    evaluate.add_argument("--seed", type=seed, default=100_000, help="first seed, disjoint from demo seeds")
    evaluate.add_argument("--subgoal-filter", choices=("kalman",), help="smooth sub-goals over time")
    evaluate.add_argument("--subgoal", choices=("sample", "mode"), default="sample",
                          help="sub-goal from a sampled GMM anchor (the paper) or the most likely one "
                               "(default: %(default)s)")
    evaluate.add_argument("--oracle", metavar="DEMOS",
                          help="demo folder: the oracle method, its ground-truth sub-goals (same seeds) instead "
                               "of the high level")
    evaluate.add_argument("--oracle-rule", choices=("reach", "stage"), default="reach",
                          help="with --oracle: move to the next sub-goal once the end-effector reaches the current "
                               "one (reach, the paper's), or also once the task's stage passes it (stage; reads "
                               "the task's stage signal) (default: %(default)s)")
    evaluate.add_argument("--execute-steps", type=positive, metavar="K",
                          help="actions executed per chunk before the next sub-goal and chunk, 1..n_action "
                               "(default: the low level's n_action, 4)")
    evaluate.add_argument("--videos", type=count, default=2, help="GIFs of the first episodes (default: 2)")
    evaluate.add_argument("--out", help="output folder (default: RUN/eval_TASK, RUN/eval_TASK_oracle with --oracle)")
    evaluate.add_argument("--max-steps", type=positive, help="episode length (default: the task's)")
    evaluate.add_argument("--ray", metavar="ADDRESS",
                          help="run the --workers chunks of seeds as tasks on a Ray cluster (an address, or auto "
                               "for the one `ray start --head` started here; needs the 'cluster' extra); the run's "
                               "levels travel through Ray's object store and the results come back here")
    add_device_flags(evaluate)  # the policy's networks inside each (CPU) worker process
    _json_flag(evaluate)
    evaluate.set_defaults(func=learn.cmd_eval)

    subgoals = sub.add_parser(
        "eval-subgoals", help="how far a high level's sub-goals land from a demo dataset's labels, per stage",
        description="Predict the sub-goal of every STRIDE-th frame of a demo dataset with a run's high level and "
                    "report the mean distance to the demo's sub-goal label (16 hand keypoints, and their "
                    "centroid) per task stage. On demos the policy never saw (e.g. expert demos from the "
                    "evaluation seeds) this is its validation error.")
    subgoals.add_argument("--run", required=True, help="run folder holding high/")
    subgoals.add_argument("--task", type=task_name, required=True, help="one of: " + ", ".join(TASK_NAMES))
    subgoals.add_argument("--demos", required=True, help="demo dataset folder (LEAP, point clouds)")
    subgoals.add_argument("--stride", type=positive, default=10, help="every STRIDE-th frame (default: %(default)s)")
    subgoals.add_argument("--subgoal", choices=("sample", "mode"), default="sample",
                          help="a sampled GMM anchor (the paper) or the most likely one (default: %(default)s)")
    subgoals.add_argument("--seed", type=seed, default=0, help="seed of the sampling (default: %(default)s)")
    subgoals.add_argument("--threads", type=positive, default=1, help="torch threads (default: %(default)s)")
    _json_flag(subgoals)
    subgoals.set_defaults(func=learn.cmd_eval_subgoals)

    report = sub.add_parser("report", help="Table 1, stage rates and plots from every evaluation under a folder",
                            description="Read every eval_info.json under EXPERIMENTS (with its run's run.json for "
                                        "the number of demos and the training seed) and write Table 1 (method x "
                                        "task x demos, success with Wilson 95%% intervals, the paper's number "
                                        "beside each cell), the stage rates, success-vs-demos plots, CSV and JSON. "
                                        "Missing cells are shown as missing, never as zero.")
    report.add_argument("experiments", help="experiments folder (e.g. experiments/)")
    report.add_argument("--out", help="output folder (default: EXPERIMENTS/report)")
    _json_flag(report)
    report.set_defaults(func=learn.cmd_report)

    robots = sub.add_parser("robots", help="robot conventions").add_subparsers(
        dest="robots_command", required=True, metavar="ROBOTS_COMMAND", parser_class=Parser)
    info = robots.add_parser("info", help="joint orders, adapter slots, keypoint links, limits")
    _json_flag(info)
    info.set_defaults(func=sim.cmd_robots_info)

    bench = sub.add_parser("bench", help="benchmarks (figures, never CI assertions)").add_subparsers(
        dest="bench_command", required=True, metavar="BENCH", parser_class=Parser)
    robot = bench.add_parser("robot", help="keypoint FK and PyBullet steps/s of the xArm6 + LEAP")
    robot.add_argument("--batch", type=positive, default=1000, help="FK batch size (default: %(default)s)")
    robot.add_argument("--repeats", type=positive, default=20, help="timed FK repeats (default %(default)s)")
    robot.add_argument("--steps", type=positive, default=100, help="control steps per run (default %(default)s)")
    _json_flag(robot)
    robot.set_defaults(func=sim.cmd_bench_robot)
    env = bench.add_parser("env", help="control steps/s of a task on one core")
    env.add_argument("--task", type=task_name, default="spray_bottle", help="one of: " + ", ".join(TASK_NAMES))
    env.add_argument("--obs", choices=("state", "pointcloud", "rgb", "all"), default="state",
                     help="observation mode (default: %(default)s)")
    env.add_argument("--steps", type=positive, default=200, help="steps per repeat (default %(default)s)")
    env.add_argument("--repeats", type=positive, default=3, help="repeats, median taken (default %(default)s)")
    _json_flag(env)
    env.set_defaults(func=sim.cmd_bench_env)
    policy = bench.add_parser("policy", help="ms per high-level call, low-level call and action chunk (one core)")
    policy.add_argument("--method", choices=method_names(), default=DEFAULT_METHOD,
                        help="the method whose levels to time (default: %(default)s)")
    policy.add_argument("--config", choices=("laptop", "paper"), default="laptop")
    policy.add_argument("--repeats", type=positive, default=10)
    add_device_flags(policy)
    _json_flag(policy)
    policy.set_defaults(func=learn.cmd_bench_policy)
    train_b = bench.add_parser("train", help="training samples per second of both levels")
    train_b.add_argument("--method", choices=method_names(), default=DEFAULT_METHOD,
                         help="the method whose levels to time (default: %(default)s)")
    train_b.add_argument("--config", choices=("laptop", "paper"), default="laptop")
    train_b.add_argument("--batch-size", type=positive,
                         help="low-level batch (default: the preset's, as in training; laptop 64)")
    train_b.add_argument("--high-batch-size", type=positive,
                         help="high-level batch (default: the preset's, as in training; laptop 16)")
    train_b.add_argument("--threads", type=positive, default=1)
    add_device_flags(train_b, amp=True)
    _json_flag(train_b)
    train_b.set_defaults(func=learn.cmd_bench_train)
    eval_b = bench.add_parser("eval", help="evaluation episodes per minute, one by one and batched (--batch-envs)")
    eval_b.add_argument("--task", type=task_name, default="pliers", help="default: %(default)s")
    eval_b.add_argument("--run", help="a trained run (default: a two-step run of the method built on the spot)")
    eval_b.add_argument("--method", choices=method_names(), default=DEFAULT_METHOD,
                        help="the method of --run (default: %(default)s)")
    eval_b.add_argument("--episodes", type=positive, default=8, help="episodes per setting (default: %(default)s)")
    eval_b.add_argument("--max-steps", type=positive, default=120, help="episode length cap (default: %(default)s)")
    eval_b.add_argument("--batch-envs", type=positive, nargs="+", default=[1, 8], metavar="N",
                        help="settings to time (default: 1 8)")
    eval_b.add_argument("--workers", type=positive, default=1, help="worker processes (default: %(default)s)")
    _json_flag(eval_b)
    eval_b.set_defaults(func=learn.cmd_bench_eval)

    from learning.cli.pretrain import add_pretrain_data_parser  # pretrain-data generate|stats|inspect

    add_pretrain_data_parser(sub, positive, _json_flag, Parser)
    from learning.cli.pretrain_learn import add_pretrain_parsers  # pretrain, eval-pretrain

    add_pretrain_parsers(sub, positive, _json_flag)
    from learning.cli.matrix import add_matrix_parser  # matrix

    add_matrix_parser(sub)
    return parser


def close_progress_bars() -> None:
    """Close every tqdm bar still open (an error raised mid-run), so the next stderr line starts on its own line.

    A closed bar keeps its last state on screen and ends its line; tqdm is only looked at if a command loaded it.
    """
    tqdm_module = sys.modules.get("tqdm")
    if tqdm_module is None:
        return
    for bar in list(getattr(tqdm_module.tqdm, "_instances", ())):
        bar.close()


def _one_line(message: object) -> str:
    return " ".join(str(message).splitlines())


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("RL_WARNINGS", "0")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        func: Callable[[argparse.Namespace], int] = args.func
        return func(args)
    except DexcraftError as err:
        close_progress_bars()
        print(f"dexcraft: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        close_progress_bars()
        print("dexcraft: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
