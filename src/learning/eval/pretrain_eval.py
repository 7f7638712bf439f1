"""``dexcraft eval-pretrain``: grasp-and-lift success of a pretrained low level on held-out G2D-Pretrain scenes.

Each episode replays the scene of one held-out trajectory — table, pedestal, object at its recorded start pose,
the floating Shadow hand at its recorded first state — and lets the pretrained canonical low level drive the
hand, conditioned on the trajectory's stage goals (the ``goal_hand_kp`` of each stage, in stage order; the next
one once the hand is within the oracle threshold of the current, as ``HierarchicalPolicy`` does with oracle
sub-goals). Observations are made as at generation time (``pretrain.recorder.Recorder``, with point clouds).
An episode succeeds when, at its end, the object has risen by the generation filter's ``min_lift``, no longer
touches its support and at least ``min_fingers`` fingers touch it: the filter the recorded trajectories passed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import write_atomic
from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.placement import Support, load_table
from dexcraft_pb.pretrain.reader import PretrainDataset
from dexcraft_pb.pretrain.recorder import Recorder, hand_keypoints, palm_to_root
from dexcraft_pb.pretrain.trajectory_config import FilterConfig, TrajectoryConfig
from dexcraft_pb.robots.keypoints import shadow_keypoints
from dexcraft_pb.robots.shadow_floating import ShadowFloating
from dexcraft_pb.sim.client import make_client
from dexcraft_pb.sim.pose import Pose
from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint
from learning.data.keys import GOAL_HAND_KP, HAND_KP, LOW_OBS_KEYS, STAGE
from learning.eval.rollout import wilson_interval
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.hp_pretrain.low import CanonicalDiffusionPolicy, CanonicalLow

RESULT_FILE = "eval_pretrain.json"
EXTRA_STEPS = 0.25  # an episode may run this share longer than the recorded trajectory


def stage_goals(td: Any) -> np.ndarray:
    """(S, 16, 3) the trajectory's sub-goals: ``goal_hand_kp`` of each stage present, in stage order."""
    stages = td[STAGE].numpy()
    goals = td[GOAL_HAND_KP].numpy()
    return np.stack([goals[np.nonzero(stages == s)[0][0]] for s in sorted(set(stages.tolist()))])


def _trajectory_config(meta: dict[str, Any]) -> TrajectoryConfig:
    """The settings the folder was generated with (the defaults where it does not say)."""
    trajectory = meta.get("generation", {}).get("trajectory")
    return TrajectoryConfig.from_dict(trajectory) if trajectory else TrajectoryConfig()


def _pose(values: np.ndarray) -> Pose:
    return Pose(tuple(float(v) for v in values[:3]), tuple(float(v) for v in values[3:7]))


def _observe(recorder: Recorder, fk: Any) -> dict[str, np.ndarray]:
    row = recorder.observe(PretrainStage.APPROACH)
    root, joints = row.pop("root_pose"), row.pop("joints")
    row[HAND_KP] = hand_keypoints(fk, root[None].astype(np.float64), joints[None].astype(np.float64))[0]
    return {key: np.asarray(row[key], dtype=np.float32) for key in LOW_OBS_KEYS}


def run_scene(dataset: PretrainDataset, index: int, policy: HierarchicalPolicy, episode_seed: int, fk: Any,
              config: TrajectoryConfig, max_steps: int | None = None) -> dict[str, Any]:
    """One episode on the scene of trajectory ``index``; returns its record."""
    info, td = dataset.info(index), dataset.stored(index)
    filters: FilterConfig = config.filter
    policy.oracle = stage_goals(td)
    policy.reset(episode_seed)
    sim = make_client()
    try:
        load_table(sim)
        supports = [Support.from_dict(info["support"]).load(sim)] if info.get("support") else []
        body = GraspObject.from_spec(info["object"], dataset.root).load(sim, _pose(td["tool_pose"][0].numpy()))
        root_pose = _pose(palm_to_root(td["qpos"][:1].numpy())[0])
        hand = ShadowFloating(sim, root_pose)
        hand.reset(root_pose, td["qpos"][0, 6:].numpy())
        recorder = Recorder(sim, hand, body, supports, filters, int(info.get("grasp_type_id", 0)), True)
        for _ in range(config.motion.settle_steps):  # as at generation, before the first recorded frame
            hand.step(np.zeros(len(hand.bounds)))
        start = recorder.object_pose()
        steps = max_steps or int(np.ceil(len(td) * (1 + EXTRA_STEPS)))
        for _ in range(steps):
            action = policy.act(_observe(recorder, fk))
            hand.step(np.clip(np.asarray(action, dtype=np.float64), -hand.bounds, hand.bounds))
        final = recorder.object_pose()
        rise = float(final.p[2] - start.p[2])
        fingers = sorted(recorder.fingers_touching())
        lifted = rise >= filters.min_lift and not recorder.on_support()
        success = bool(lifted and len(fingers) >= filters.min_fingers)
    finally:
        sim.disconnect()
    return {"trajectory": index, "grasp_type": info.get("grasp_type"), "steps": steps, "rise_m": round(rise, 4),
            "fingers": fingers, "subgoals_reached": int(policy.state.oracle_index), "success": success}


def evaluate_pretrain(run: str | Path, data: str | Path, episodes: int, seed: int = 0,
                      out: str | Path | None = None, max_steps: int | None = None,
                      device: str | torch.device | None = None) -> dict[str, Any]:
    """Run ``episodes`` held-out scenes of ``data`` (a seeded order, repeated if the folder holds fewer) with
    the pretrained low level of ``run`` (its network on ``device``, the CPU by default); writes
    ``OUT/eval_pretrain.json`` atomically and returns its content."""
    run = Path(run)
    path = checkpoint_path(run)
    if not path.is_file():
        raise DexcraftError(f"{run}: no pretraining run (expected {path})")
    meta = checkpoint_meta(load_checkpoint(path))
    if meta.get("policy_config", {}).get("hand") != "shadow":
        raise DexcraftError(f"{run}: not a pretraining run of the canonical low level (dexcraft pretrain)")
    low = CanonicalDiffusionPolicy.from_run(run, device=device)
    dataset = PretrainDataset(data, pointcloud=False)
    if len(dataset) == 0:
        raise DexcraftError(f"{data}: holds no trajectories")
    torch.set_num_threads(1)
    order = np.random.default_rng(seed).permutation(len(dataset))
    policy = HierarchicalPolicy(CanonicalLow(low, "shadow"), oracle=np.zeros((1, 16, 3)),  # type: ignore[arg-type]
                                seed=seed)
    fk, config = shadow_keypoints(), _trajectory_config(dataset.meta)
    start = time.perf_counter()
    rows = [run_scene(dataset, int(order[k % len(order)]), policy, seed + k, fk, config, max_steps)
            for k in range(episodes)]
    successes = sum(r["success"] for r in rows)
    lo, hi = wilson_interval(successes, episodes)
    result = {"run": str(run), "data": str(data), "episodes": episodes, "seed": seed,
              "successes": successes, "success_rate": successes / episodes, "ci95": [lo, hi],
              "wall_s": round(time.perf_counter() - start, 1), "per_episode": rows}
    out_dir = Path(out) if out else run / "eval_pretrain"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / RESULT_FILE, json.dumps(result, indent=2) + "\n")
    result["path"] = str(out_dir / RESULT_FILE)
    return result
