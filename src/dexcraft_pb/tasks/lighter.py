"""Lighter: grasp a flip-top lighter, bring it in front of the reference object, flip the lid open.

Task Description:
    Grasp a flip-top lighter standing on the table, move it to the goal pose in front of a reference object, and
    flip the lid open with the thumb.

Randomizations:
    - tool xy uniform in a 0.1 × 0.1 m square centred at (-0.1, 0) on the table; z-rotation in (-30°, 30°)
    - goal xy in the same square, z-rotation in (-30°, 30°), y-rotation in (-15.0°, 15.0°), height 0.1–0.3 m above
      the tool's spawn height

Success Conditions:
    - the tool within 0.04 m and 30° of the goal pose, and
    - the lid opened past its threshold (ToolSpec.threshold).

Episode Length:
    300 control steps (15 s at 20 Hz; the paper states none). The scripted expert's successful
    episodes on seeds 100000-100029 (90% success) take 175 steps on average and 264 at most, so the
    cap leaves a learned policy 1.7x the expert's time: room for a slower approach or a second try,
    without letting a policy that has stalled run on.
"""

from __future__ import annotations

from dexcraft_pb.registration import register_task
from dexcraft_pb.tasks.base import DexToolTask, Randomization


@register_task("lighter", max_episode_steps=300)
class LighterTask(DexToolTask):
    tool_name = "lighter"
    randomization = Randomization(goal_pitch=(-15.0, 15.0))
