"""``dexcraft pretrain-data``: generate G2D-Pretrain trajectories and report on a folder of them.

``generate --source synth|graspxl-style|dexonomy PATH --num N --workers K --out DIR [--seed S] [--ray ADDRESS]
[--approach-only]`` fills DIR with N accepted trajectories (a rerun resumes); ``stats DIR [--json]`` (alias
``inspect``) prints the grasp-type table, acceptance, sizes and workspace bounds and writes the figures;
``convert-graspxl SRC --objects DIR --out DIR`` turns GraspXL's released Allegro trajectory files into a folder of
the same format (``dexcraft_pb.pretrain.graspxl``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import check_output_dir
from learning.cli.argtypes import seed


def add_pretrain_data_parser(sub: Any, positive: Callable[[str], int],
                             json_flag: Callable[[argparse.ArgumentParser], None], parser_class: type) -> None:
    """The ``pretrain-data`` sub-commands, added to the top-level sub-parsers ``sub``."""
    group = sub.add_parser("pretrain-data", help="G2D-Pretrain: grasp trajectories for low-level pretraining")
    commands = group.add_subparsers(dest="pretrain_command", required=True, metavar="PRETRAIN_COMMAND",
                                    parser_class=parser_class)
    gen = commands.add_parser("generate", help="turn static grasps into simulated trajectories (resumable)",
                              description="Plan, simulate and filter grasp trajectories on the floating Shadow "
                                          "hand; stores exactly --num accepted ones in --out.")
    gen.add_argument("--source", nargs="+", required=True, metavar="SOURCE",
                     help="'synth' (built-in synthesizer, the 31 taxonomy types), 'graspxl-style' (the same "
                          "synthesizer on 3 power grasp types with approach directions sampled in a 60-degree cone: "
                          "GraspXL's kind of diversity, not GraspXL data) or 'dexonomy PATH' (a Dexonomy grasp folder)")
    gen.add_argument("--num", type=positive, required=True, help="accepted trajectories wanted")
    gen.add_argument("--workers", type=positive, default=1, help="worker processes (default: %(default)s)")
    gen.add_argument("--out", required=True, help="dataset folder (a rerun with the same settings resumes it)")
    gen.add_argument("--seed", type=seed, default=0, help="generation seed (default: %(default)s)")
    gen.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster (needs the 'cluster' extra)")
    gen.add_argument("--approach-only", action="store_true", help="trajectories end at the grasp")
    gen.add_argument("--store-pointcloud", action="store_true",
                     help="keep float16 clouds per step instead of re-rendering them at load time (~9 kB per step)")
    gen.add_argument("--shard-size", type=positive, default=256, help="trajectories per shard (default: %(default)s)")
    from dexcraft_pb.pretrain.grasp_types import TYPE_WEIGHTS

    gen.add_argument("--type-weights", choices=TYPE_WEIGHTS, default="uniform",
                     help="synth: grasp types cycled uniformly or drawn with the paper's Table 10 counts as weights "
                          "(default: %(default)s)")
    gen.add_argument("--max-attempts", type=positive, help="give up after this many attempts (default 20 x num + 100)")
    json_flag(gen)
    gen.set_defaults(func=cmd_pretrain_generate)
    conv = commands.add_parser("convert-graspxl", help="GraspXL Allegro trajectory files -> a G2D-Pretrain folder",
                               description="Replay GraspXL's released Allegro trajectories (.npy) kinematically in "
                                           "the canonical Shadow space (every 5th 100 Hz frame, i.e. 20 Hz) and "
                                           "store them in the G2D-Pretrain format, so `dexcraft pretrain --data` "
                                           "reads them. Files are read with a numpy-only unpickler; a file "
                                           "outside the documented format stops the run before anything is "
                                           "written. A rerun resumes.")
    conv.add_argument("src", help="a GraspXL .npy file or a folder of them (e.g. allegro_dataset_1/large)")
    conv.add_argument("--objects", required=True,
                      help="GraspXL's object folder (object_dataset), searched for <objaverse_id>.obj")
    conv.add_argument("--out", required=True, help="dataset folder (a rerun with the same input resumes it)")
    conv.add_argument("--num", type=positive, help="convert only the first N files, sorted by path (default: all)")
    conv.add_argument("--shard-size", type=positive, default=256, help="trajectories per shard (default: %(default)s)")
    json_flag(conv)
    conv.set_defaults(func=cmd_pretrain_convert_graspxl)
    for name in ("stats", "inspect"):
        stats = commands.add_parser(name, help="grasp-type counts, acceptance, sizes, workspace, figures"
                                    + (" (alias of stats)" if name == "inspect" else ""))
        stats.add_argument("path", help="G2D-Pretrain folder")
        stats.add_argument("--figures", help="folder for the PNGs (default: PATH/stats)")
        stats.add_argument("--no-figures", action="store_true", help="write no PNGs")
        stats.add_argument("--compare", help="a downstream demo dataset (with point clouds) to draw against")
        stats.add_argument("--cloud-trajectories", type=positive, default=24,
                           help="trajectories sampled for the point-cloud statistics (default: %(default)s)")
        json_flag(stats)
        stats.set_defaults(func=cmd_pretrain_stats)


def _source(values: list[str]) -> tuple[str, str | None]:
    from dexcraft_pb.pretrain.generator import SOURCES

    kind, rest = values[0], values[1:]
    if kind not in SOURCES:
        raise DexcraftError(f"unknown grasp source {kind!r}; sources: {', '.join(SOURCES)}")
    if kind == "dexonomy" and len(rest) != 1:
        raise DexcraftError("--source dexonomy needs exactly one path: --source dexonomy PATH")
    if kind != "dexonomy" and rest:
        raise DexcraftError(f"--source {kind} takes no path")
    return kind, rest[0] if rest else None


def cmd_pretrain_generate(args: argparse.Namespace) -> int:
    from dexcraft_pb.pretrain.generator import GenerateConfig, generate
    from dexcraft_pb.pretrain.storage import first_trajectory_bytes

    check_output_dir(args.out, first_trajectory_bytes(args.store_pointcloud))
    kind, path = _source(args.source)
    if args.ray is not None:  # connect before anything is written: no cluster is one line and no folder
        from dexcraft_pb.cluster import ray_module

        ray_module(args.ray)
    config = GenerateConfig(source=kind, source_path=path, num=args.num, out=args.out, workers=args.workers,
                            seed=args.seed, ray_address=args.ray, approach_only=args.approach_only,
                            store_pointcloud=args.store_pointcloud, shard_size=args.shard_size,
                            max_attempts=args.max_attempts, type_weights=args.type_weights)
    summary = generate(config, progress=not args.json)
    if args.json:
        print(json.dumps(summary))
        return 0
    run = summary["this_run"]
    rate = run["trajectories_per_core_hour"]
    print(f"{summary['num_trajectories']} trajectories in {summary['out']} ({summary['attempted']} attempts, "
          f"acceptance {summary['acceptance_rate']:.0%} of {summary['tried']} grasps tried)")
    print(f"this run: {run['accepted']} in {run['wall_s']:.0f} s on {run['workers']} worker(s)"
          + (f", {rate:.0f} per core-hour" if rate else ""))
    if "stopped" in summary:
        print(f"stopped early: {summary['stopped']}")
    return 0


def cmd_pretrain_convert_graspxl(args: argparse.Namespace) -> int:
    from dexcraft_pb.pretrain.graspxl import convert_graspxl

    check_output_dir(args.out)
    summary = convert_graspxl(args.src, args.objects, args.out, num=args.num, shard_size=args.shard_size,
                              progress=not args.json)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"{summary['num_trajectories']} GraspXL trajectories in {summary['out']} "
          f"({summary['converted']} converted now, {summary['clipped_steps']} steps with clipped actions)")
    return 0


def cmd_pretrain_stats(args: argparse.Namespace) -> int:
    from dexcraft_pb.pretrain.stats import dataset_stats, format_table

    figures = None if args.no_figures else (args.figures or str(Path(args.path) / "stats"))
    summary = dataset_stats(args.path, figures=figures, cloud_trajectories=args.cloud_trajectories,
                            compare=args.compare)
    for name, skipped in summary.get("skipped_lines", {}).items():
        print(f"dexcraft: warning: {Path(args.path) / name}: {skipped} unreadable line(s) left out of the counts",
              file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(format_table(summary))
    rate = summary["acceptance_rate"]
    print(f"\n{summary['num_trajectories']} trajectories, {summary['num_steps']} steps (mean length "
          f"{summary['mean_length']:.0f}); acceptance {'n/a' if rate is None else f'{rate:.1%}'} of "
          f"{summary['num_tried']} grasps tried ({summary['num_attempts']} attempts)")
    if summary["rejection_reasons"]:
        print("rejections: " + ", ".join(f"{k} {v}" for k, v in summary["rejection_reasons"].items()))
    print(f"size: {summary['bytes_per_trajectory'] / 1000:.1f} kB per trajectory "
          f"({summary['allocated_bytes_per_trajectory'] / 1000:.1f} kB allocated), point clouds: "
          f"{summary['pointcloud']}")
    for part in ("palm", "object"):
        bounds = summary["workspace"][part]
        if bounds:
            print(f"{part} workspace: min {bounds['min']}, max {bounds['max']} (m)")
    if summary["trajectories_per_core_hour"]:
        print(f"throughput: {summary['trajectories_per_core_hour']:.0f} valid trajectories per core-hour")
    for name, path in summary.get("figures", {}).items():
        print(f"figure {name}: {path}")
    return 0
