"""Pen: take a click pen out of its stand, bring its tip to the reference object, click the button.

Task Description:
    Grasp a click pen standing in a 0.06 × 0.06 × 0.05 m stand, move it to the goal pose with its tip by the
    reference disc, and press the button with the thumb.

Randomizations:
    - tool xy uniform in a 0.1 × 0.1 m square centred at (-0.1, 0) on the table; z-rotation in (-30°, 30°); the pen
      stands in its stand
    - goal xy in the same square, z-rotation in (-30°, 30°), y-rotation in (-60.0°, 0.0°), height 0.1–0.3 m above
      the tool's spawn height

Success Conditions:
    - the tool within 0.04 m and 30° of the goal pose, and
    - the button pressed past its threshold (ToolSpec.threshold, metres).

Episode Length:
    400 control steps (20 s at 20 Hz; the paper states none). The scripted expert's successful
    episodes on seeds 100000-100029 (83% success) take 211 steps on average and 248 at most, so the
    cap leaves a learned policy 1.9x the expert's time: room for a slower approach or a second try,
    without letting a policy that has stalled run on.
"""

from __future__ import annotations

from dexcraft_pb.registration import register_task
from dexcraft_pb.tasks.base import DexToolTask, Randomization


@register_task("pen", max_episode_steps=400)
class PenTask(DexToolTask):
    tool_name = "pen"
    randomization = Randomization(goal_pitch=(-60.0, 0.0))
