"""``dexcraft matrix``: the experiment matrix of tox.ini (a label's envs), run in dependency order.

``matrix --label smoke|table1 [--envs PATTERN[,PATTERN]] [--ray ADDRESS] [--dry-run] [--tox-ini PATH]`` reads
the cells from tox itself (``learning.matrix``) and runs them one at a time here, or as Ray tasks on a cluster.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from learning.matrix import read_cells

LABELS = ("smoke", "table1")


def add_matrix_parser(sub: Any) -> None:
    """The ``matrix`` sub-command, added to the top-level sub-parsers ``sub``."""
    matrix = sub.add_parser(
        "matrix", help="run a label of the tox matrix (smoke, table1) in dependency order, here or on Ray",
        description="Read the envs of --label from tox.ini through tox (their commands, depends and set_env; tox.ini "
                    "stays the one definition of the matrix) and run each env's commands in the folder of tox.ini. "
                    "An env starts once the selected envs it depends on succeeded; one whose dependency failed is "
                    "skipped. Every command resumes, so a rerun continues where the last one stopped. With --ray "
                    "each env is a Ray task: the folders its commands name travel to it through the object store "
                    "and the files it writes come back here before the envs depending on it start.")
    matrix.add_argument("--label", choices=LABELS, required=True, help="the envs of this tox label")
    matrix.add_argument("--envs", metavar="PATTERN",
                        help="only the envs matching these comma-separated globs, e.g. 'sources-*,mimicgen-*' "
                             "(a dependency left out is taken as done)")
    matrix.add_argument("--ray", metavar="ADDRESS",
                        help="run the envs as Ray tasks (an address, or auto for the cluster `ray start --head` "
                             "started here; needs the 'cluster' extra)")
    matrix.add_argument("--cpus-per-env", type=float, default=1.0, metavar="N",
                        help="with --ray: CPUs Ray reserves per env (default: %(default)s)")
    matrix.add_argument("--dry-run", action="store_true", help="print the plan (envs in order with their depends)")
    matrix.add_argument("--tox-ini", default="tox.ini", help="the matrix (default: ./%(default)s)")
    matrix.add_argument("--json", action="store_true", help="print one JSON object (each env's outcome) last")
    matrix.set_defaults(func=cmd_matrix)


def cmd_matrix(args: argparse.Namespace) -> int:
    from learning.matrix import plan_lines, run_local, run_ray

    patterns = [p for p in (args.envs or "").split(",") if p]
    cells = read_cells(args.tox_ini, args.label, patterns)
    if args.dry_run:
        print("\n".join(plan_lines(cells)))
        return 0
    cwd = Path(args.tox_ini).resolve().parent  # tox runs commands in the folder of tox.ini
    if args.ray is None:
        status = run_local(cells, cwd, progress=not args.json)
    else:
        status = run_ray(cells, cwd, args.ray, progress=not args.json, cpus=args.cpus_per_env)
    failed = {name: outcome for name, outcome in status.items() if outcome != 0}
    if args.json:
        print(json.dumps({"label": args.label, "envs": {n: "ok" if o == 0 else list(o) for n, o in status.items()}}))
    else:
        for name, (kind, why) in failed.items():
            print(f"{name}: {kind} ({'exit ' + str(why) if kind == 'failed' else 'needs ' + why})")
        print(f"{len(status) - len(failed)} of {len(status)} envs of {args.label} done")
    return 1 if failed else 0
