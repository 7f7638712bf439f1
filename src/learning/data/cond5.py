"""The Cond-5 hand keypoints (palm + four fingertips) of LEAP demos and observations, by FK of the joint states.

Demo sets and observations carry the 16 link-origin keypoints (``hand_kp``, ``goal_hand_kp``). The Cond-5
ablation (paper appendix D.1) conditions on 5: the palm and the four fingertips. Their links are
``joint_orders.LEAP_KEYPOINT_LINKS_5`` — ``palm_lower`` (keypoint 0 of the 16 as well) and the fixed tip frames
``index_tip_head``, ``middle_tip_head``, ``ring_tip_head``, ``thumb_tip_head`` at the finger pads' ends. The tip
frames are not among the 16 (those hold the distal links' *origins*, ``fingertip*``, at the last joint), so the
5 keypoints are computed, not picked: pytorch-kinematics FK of the recorded 22-D ``qpos`` of xArm6 + LEAP, put in
the world by the robot's fixed base pose (``xarm6_leap.DEFAULT_BASE_POSE``, where every task mounts the arm).
Sub-goal labels are cut from the 5-keypoint track by the dataset's own sub-goal rule, exactly as the 16-keypoint
labels are cut from ``hand_kp``; no demo is re-collected.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from dexcraft_pb.demos.dataset import DemoDataset, rule_labels, subgoal_rule
from dexcraft_pb.keys import GOAL_HAND_KP, HAND_KP, QPOS
from dexcraft_pb.robots.joint_orders import LEAP_KEYPOINT_LINKS_5
from dexcraft_pb.robots.keypoints import arm_hand_keypoints, to_world
from dexcraft_pb.robots.xarm6_leap import DEFAULT_BASE_POSE

COND5_LINKS = LEAP_KEYPOINT_LINKS_5
N_COND5_KEYPOINTS = len(COND5_LINKS)


class QposKeypoints:
    """World positions of a LEAP keypoint set (16, or the 5 of ``COND5_LINKS``) from xArm6 + LEAP joint states.

    ``__call__(qpos)``: (..., 22) joint positions (arm, then LEAP in paper order) -> (..., n, 3) float32, metres.
    FK runs in float64, so the only rounding is the float32 of the stored ``qpos`` and of the output.
    """

    def __init__(self, n: int = N_COND5_KEYPOINTS) -> None:
        self.fk = arm_hand_keypoints(n, dtype=torch.float64)
        self.base_xyz = torch.tensor(DEFAULT_BASE_POSE.p, dtype=torch.float64)
        self.base_xyzw = torch.tensor(DEFAULT_BASE_POSE.q_xyzw, dtype=torch.float64)

    def __call__(self, qpos: torch.Tensor | np.ndarray) -> torch.Tensor:
        q = torch.as_tensor(qpos, dtype=torch.float64)
        flat = q.reshape(-1, q.shape[-1])
        points = to_world(self.fk(flat), self.base_xyz.expand(len(flat), 3), self.base_xyzw.expand(len(flat), 4))
        return points.reshape(*q.shape[:-1], len(self.fk.link_names), 3).to(torch.float32)


def cond5_trajectory(td: TensorDict, keypoints: QposKeypoints, rule: str) -> TensorDict:
    """A stored trajectory [T] with ``hand_kp`` (T, 5, 3) from its ``qpos`` and ``goal_hand_kp`` (T, 5, 3) cut
    from those by sub-goal ``rule`` (the dataset's); every other key as stored."""
    out = td.clone(recurse=False)
    out[HAND_KP] = keypoints(td[QPOS])
    out[GOAL_HAND_KP] = torch.as_tensor(rule_labels(out, rule))
    return out


def cond5_observation(obs: dict[str, np.ndarray], keypoints: QposKeypoints) -> dict[str, np.ndarray]:
    """An environment observation with its ``hand_kp`` replaced by the 5 keypoints of its ``qpos``."""
    return {**obs, HAND_KP: keypoints(obs[QPOS]).numpy()}


class Cond5Demos:
    """A demo dataset seen with 5 keypoints: iterating yields ``cond5_trajectory`` of each stored trajectory
    (what the policies' samplers read: ``DemoWindows``, ``DemoFrames``)."""

    def __init__(self, dataset: DemoDataset) -> None:
        self.dataset = dataset
        self.meta: dict[str, Any] = dataset.meta
        self.rule = subgoal_rule(dataset.meta)
        self.keypoints = QposKeypoints()

    def __len__(self) -> int:
        return len(self.dataset)

    def trajectory(self, index: int) -> TensorDict:
        return cond5_trajectory(self.dataset.trajectory(index), self.keypoints, self.rule)

    def __iter__(self) -> Iterator[TensorDict]:
        for index in range(len(self)):
            yield self.trajectory(index)
