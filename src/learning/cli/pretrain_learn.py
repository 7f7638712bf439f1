"""``dexcraft pretrain`` and ``dexcraft eval-pretrain``: the canonical low level on G2D-Pretrain folders.

``pretrain --data DIR [--data DIR2 ...] --config laptop|paper --out RUN [--steps N] [--seed S] [--batch-size B]
[--zero-goal]`` trains it (resumable; ``--zero-goal``: the goal-zeroed low level that ``dp3_pt`` fine-tunes);
``eval-pretrain --run RUN --data HELD_OUT_DIR --episodes N [--seed S] [--out DIR] [--json]`` replays held-out
scenes with the floating Shadow hand and reports grasp-and-lift success.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

from learning.device import add_device_flags, check_amp, resolve_device


def add_pretrain_parsers(sub: Any, positive: Callable[[str], int],
                         json_flag: Callable[[argparse.ArgumentParser], None]) -> None:
    """The ``pretrain`` and ``eval-pretrain`` commands, added to the top-level sub-parsers ``sub``."""
    pre = sub.add_parser("pretrain", help="pretrain the canonical low level on G2D-Pretrain folders (resumable)",
                         description="Train the hp_pretrain low level (canonical 28-D Shadow space) on the windows "
                                     "of one or more G2D-Pretrain folders; rerunning the same command resumes.")
    pre.add_argument("--data", action="append", required=True, metavar="DIR",
                     help="G2D-Pretrain folder (repeat to mix several)")
    pre.add_argument("--config", choices=("laptop", "paper"), default="laptop",
                     help="laptop: sized for 2 CPU cores; paper: the paper's hyperparameters")
    pre.add_argument("--out", required=True, help="run folder (e.g. runs/pretrain)")
    pre.add_argument("--steps", type=positive, help="optimizer steps (default: the --config preset's)")
    pre.add_argument("--batch-size", type=positive, help="windows per step (default: the --config preset's)")
    pre.add_argument("--seed", type=int, default=0, help="seed of weights, batches and noise (default: %(default)s)")
    pre.add_argument("--threads", type=positive, default=2, help="torch threads (default: %(default)s)")
    pre.add_argument("--zero-goal", action="store_true",
                     help="feed an all-zero goal (the DP3-PT baseline's pretraining, which train low --method dp3_pt "
                          "--init-from fine-tunes; default: the stage-end keypoints, for hp_pretrain)")
    add_device_flags(pre, amp=True)
    json_flag(pre)
    pre.set_defaults(func=cmd_pretrain)

    ev = sub.add_parser("eval-pretrain", help="grasp-and-lift success of a pretrained low level on held-out scenes",
                        description="Replay held-out G2D-Pretrain scenes with the floating Shadow hand driven by "
                                    "the pretrained low level, fed each trajectory's stage goals.")
    ev.add_argument("--run", required=True, help="pretraining run folder (dexcraft pretrain --out)")
    ev.add_argument("--data", required=True, help="held-out G2D-Pretrain folder")
    ev.add_argument("--episodes", type=positive, default=20, help="episodes (default: %(default)s)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the scene order and the sampling")
    ev.add_argument("--max-steps", type=positive, help="steps per episode (default: 1.25 x the recorded length)")
    ev.add_argument("--out", help="output folder (default: RUN/eval_pretrain)")
    add_device_flags(ev)
    json_flag(ev)
    ev.set_defaults(func=cmd_eval_pretrain)


def cmd_pretrain(args: argparse.Namespace) -> int:
    import torch

    from learning.train.pretrain import pretrain_low

    device = resolve_device(args.device)
    check_amp(args.amp, device)
    torch.set_num_threads(args.threads)
    summary = pretrain_low(args.data, args.out, preset=args.config, steps=args.steps, batch_size=args.batch_size,
                           seed=args.seed, progress=not args.json, device=device, amp=args.amp,
                           zero_goal=args.zero_goal)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"pretrained the low level to step {summary['step']} in {args.out} (final loss "
              f"{summary['final_loss']:.4g}, {summary['samples_per_s']} samples/s)")
    return 0


def cmd_eval_pretrain(args: argparse.Namespace) -> int:
    from learning.eval.pretrain_eval import evaluate_pretrain

    result = evaluate_pretrain(args.run, args.data, args.episodes, seed=args.seed, out=args.out,
                               max_steps=args.max_steps, device=resolve_device(args.device))
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "per_episode"}))
    else:
        lo, hi = result["ci95"]
        print(f"grasp and lift: {result['successes']}/{result['episodes']} ({100 * result['success_rate']:.1f}%, "
              f"95% CI {100 * lo:.1f}-{100 * hi:.1f}) -> {result['path']}")
    return 0
