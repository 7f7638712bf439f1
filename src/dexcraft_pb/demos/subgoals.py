"""Sub-goal labels from stage signals (the paper's e_g(t)).

A trajectory's ``stage`` (per step, a ``keys.Stage``: grasp, align, trigger; monotone) splits it into up to three
segments. The sub-goal frame of a segment is its last frame — the first frame of the next stage, or the
trajectory's last frame for the final segment — and ``goal_hand_kp[t]`` is the hand keypoints at the sub-goal
frame of the segment that step t belongs to.

Two rules cut the segments (``SUBGOAL_RULES``):

- ``first-aligned`` (the default): the task's own stages. The task counts the tool aligned as soon as it enters
  the success tolerance (4 cm, 30°), so the aligning sub-goal holds the tool at the edge of the tolerance
  (4.4-4.9 cm from the goal in the spray bottle and pliers demos).
- ``closest-approach``: the aligning segment runs on to the frame where the tool comes closest to its goal pose
  (``subgoal_stages``; needs the tool and goal poses, which every stored demo has), so its sub-goal holds the
  tool on the goal (0.04 cm spray bottle, 0.14 cm pliers).

Measured (README), neither is better on both tasks, so the default stays the task's stages.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from dexcraft_pb.keys import Stage
from dexcraft_pb.sim.pose import pose_errors

if TYPE_CHECKING:  # the CLI imports the rule names; the simulator loads only when poses are scored
    from dexcraft_pb.tasks.base import SuccessThresholds

SUBGOAL_RULES = ("first-aligned", "closest-approach")
DEFAULT_SUBGOAL_RULE = "first-aligned"


def subgoal_frames(stage: np.ndarray) -> np.ndarray:
    """(T,) monotone stage ids -> (T,) index of the sub-goal frame for every step."""
    stage = np.asarray(stage)
    if stage.ndim != 1 or len(stage) == 0:
        raise ValueError(f"stage must be a non-empty 1-D array, got shape {stage.shape}")
    if np.any(np.diff(stage) < 0):
        raise ValueError("stage must be non-decreasing (a stage is never left for an earlier one)")
    last = len(stage) - 1
    # End frame of stage s: the first frame at a later stage (the moment the stage is completed), else the last.
    ends = {}
    for s in np.unique(stage).tolist():  # the stages present: tool-task and pretraining stages alike
        later = np.nonzero(stage > s)[0]
        ends[s] = int(later[0]) if len(later) else last
    return np.array([ends[int(s)] for s in stage], dtype=np.int64)


def pose_error_score(tool_pose: np.ndarray, goal_pose: np.ndarray,
                     thresholds: SuccessThresholds | None = None) -> np.ndarray:
    """(T, 7) tool and goal poses (xyz + quaternion xyzw) -> (T,) position and rotation error, each in units of
    the task's success tolerance (default: the tasks' ``SuccessThresholds``), summed (1 + 1 on the edge of the
    tolerance, 0 on the goal)."""
    from dexcraft_pb.tasks.base import SuccessThresholds

    thresholds = thresholds or SuccessThresholds()
    tool_pose, goal_pose = np.asarray(tool_pose), np.asarray(goal_pose)
    if tool_pose.ndim != 2 or tool_pose.shape[1] != 7 or goal_pose.shape != tool_pose.shape:
        raise ValueError(f"tool and goal poses must both be (T, 7), got {tool_pose.shape} and {goal_pose.shape}")
    position, rotation_deg = pose_errors(tool_pose, goal_pose)
    return position / thresholds.position + rotation_deg / thresholds.rotation_deg


def subgoal_stages(stage: np.ndarray, tool_pose: np.ndarray, goal_pose: np.ndarray) -> np.ndarray:
    """The stages the sub-goals are cut from: the task's ``stage`` with the aligning segment extended from the
    frame the tool entered the tolerance to the frame, at or after it, where the tool is closest to its goal."""
    stage = np.asarray(stage)
    out = stage.copy()
    aligned = np.nonzero(stage >= Stage.TRIGGER)[0]
    if len(aligned) == 0:
        return out
    score = pose_error_score(tool_pose, goal_pose)
    closest = int(aligned[np.argmin(score[aligned])])
    out[aligned[aligned < closest]] = Stage.ALIGN
    return out


def _rule_stages(stage: np.ndarray, rule: str, tool_pose: np.ndarray | None,
                 goal_pose: np.ndarray | None) -> np.ndarray:
    if rule not in SUBGOAL_RULES:
        raise ValueError(f"unknown sub-goal rule {rule!r}; rules: {', '.join(SUBGOAL_RULES)}")
    if rule == "first-aligned":
        return np.asarray(stage)
    if tool_pose is None or goal_pose is None:
        raise ValueError("the closest-approach rule needs the tool and goal poses")
    return subgoal_stages(stage, tool_pose, goal_pose)


def stage_end_frames(stage: np.ndarray, rule: str = DEFAULT_SUBGOAL_RULE, tool_pose: np.ndarray | None = None,
                     goal_pose: np.ndarray | None = None) -> list[int]:
    """Sorted distinct sub-goal frames of a trajectory (one per stage it visits) under ``rule``."""
    return sorted(set(subgoal_frames(_rule_stages(stage, rule, tool_pose, goal_pose)).tolist()))


def subgoal_labels(hand_kp: np.ndarray, stage: np.ndarray, rule: str = DEFAULT_SUBGOAL_RULE,
                   tool_pose: np.ndarray | None = None, goal_pose: np.ndarray | None = None) -> np.ndarray:
    """(T, K, 3) keypoints + (T,) stages -> (T, K, 3) goal keypoints ``goal_hand_kp`` under ``rule`` (the
    closest-approach rule also needs the (T, 7) tool and goal poses)."""
    hand_kp = np.asarray(hand_kp)
    if hand_kp.ndim != 3 or hand_kp.shape[0] != len(stage):
        raise ValueError(f"hand_kp must be (T, K, 3) with T = len(stage) = {len(stage)}, got {hand_kp.shape}")
    return hand_kp[subgoal_frames(_rule_stages(stage, rule, tool_pose, goal_pose))]
