"""Spray bottle: grasp the bottle, bring it in front of the cloth, squeeze the trigger.

Task Description:
    Grasp a trigger spray bottle standing on the table, move it to the goal pose in front of a cloth, and squeeze
    the trigger with the index finger.

Randomizations:
    - tool xy uniform in a 0.1 × 0.1 m square centred at (-0.1, 0) on the table; z-rotation in (-30°, 30°)
    - goal xy in the same square, z-rotation in (-30°, 30°), y-rotation in (-60.0°, 0.0°), height 0.1–0.3 m above
      the tool's spawn height

Success Conditions:
    - the tool within 0.04 m and 30° of the goal pose, and
    - the trigger squeezed to at least 0.3 rad.

Episode Length:
    300 control steps (15 s at 20 Hz; the paper states none). The scripted expert's successful
    episodes on seeds 100000-100029 (100% success) take 131 steps on average and 144 at most, so the
    cap leaves a learned policy 2.3x the expert's time: room for a slower approach or a second try,
    without letting a policy that has stalled run on.
"""

from __future__ import annotations

from dexcraft_pb.registration import register_task
from dexcraft_pb.tasks.base import DexToolTask, Randomization


@register_task("spray_bottle", max_episode_steps=300)
class SprayBottleTask(DexToolTask):
    tool_name = "spray_bottle"
    randomization = Randomization(goal_pitch=(-60.0, 0.0))
