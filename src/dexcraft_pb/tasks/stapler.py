"""Stapler: pick up a stapler lying on its side, stand it at the goal, press the top arm.

Task Description:
    Grasp a stapler lying on its side on the table, move it upright to the goal pose with the reference sheets
    between arm and base, and press the top arm down.

Randomizations:
    - tool xy uniform in a 0.1 × 0.1 m square centred at (-0.1, 0) on the table; z-rotation in (-30°, 30°); the
      stapler lies on its side
    - goal xy in the same square, z-rotation in (-30°, 30°), y-rotation in (-15.0°, 15.0°), height 0.1–0.3 m above
      the tool's spawn height

Success Conditions:
    - the tool within 0.04 m and 30° of the goal pose, and
    - the arm pressed to at most the threshold angle (ToolSpec.threshold).

Episode Length:
    300 control steps (15 s at 20 Hz; the paper states none). The scripted expert's successful
    episodes on seeds 100000-100029 (100% success) take 140 steps on average and 150 at most, so the
    cap leaves a learned policy 2.1x the expert's time: room for a slower approach or a second try,
    without letting a policy that has stalled run on.
"""

from __future__ import annotations

from dexcraft_pb.registration import register_task
from dexcraft_pb.tasks.base import DexToolTask, Randomization


@register_task("stapler", max_episode_steps=300)
class StaplerTask(DexToolTask):
    tool_name = "stapler"
    randomization = Randomization(goal_pitch=(-15.0, 15.0))
