"""Summaries of a dataset folder (``dexcraft demos inspect``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.dataset import DemoDataset, subgoal_rule
from dexcraft_pb.demos.subgoals import stage_end_frames
from dexcraft_pb.keys import Stage, stage_name


def inspect_dataset(root: str | Path) -> dict[str, Any]:
    ds = DemoDataset(root)
    lengths, successes, frames = [], [], []
    durations: dict[int, list[int]] = {int(s): [] for s in Stage}
    for td in ds:
        stage = td["stage"].numpy()
        lengths.append(len(stage))
        successes.append(bool(td["success"][-1]))
        for s in durations:
            durations[s].append(int((stage == s).sum()))
        frames.append(stage_end_frames(stage, subgoal_rule(ds.meta), td["tool_pose"].numpy(),
                                       td["goal_pose"].numpy()))
    meta = ds.meta
    attempted = meta.get("attempted_seeds")
    summary = {
        "root": str(root),
        "task": meta.get("task"),
        "hand": meta.get("hand"),
        "source": meta.get("source"),
        "obs_mode": meta.get("obs_mode"),
        "num_trajectories": len(ds),
        "num_steps": int(sum(lengths)),
        "mean_length": float(np.mean(lengths)) if lengths else 0.0,
        "min_length": int(min(lengths)) if lengths else 0,
        "max_length": int(max(lengths)) if lengths else 0,
        "success_rate": float(np.mean(successes)) if successes else 0.0,
        "mean_stage_steps": {stage_name(s): float(np.mean(steps)) if lengths else 0.0
                             for s, steps in durations.items()},
        "subgoal_frames": frames[:10],
        "subgoal_rule": subgoal_rule(meta),
        "bytes_on_disk": ds.bytes_on_disk(),
        "bytes_per_trajectory": ds.bytes_on_disk() // max(len(ds), 1),
    }
    if attempted:
        summary["attempted_episodes"] = len(attempted)
        summary["generation_success_rate"] = len(ds) / len(attempted)
    if "failure_reasons" in meta:
        summary["failure_reasons"] = meta["failure_reasons"]
    if meta.get("generation_cpu_s"):
        summary["generation_cpu_s"] = meta["generation_cpu_s"]
        summary["demos_per_cpu_min"] = round(60 * len(ds) / meta["generation_cpu_s"], 2)
    return summary
