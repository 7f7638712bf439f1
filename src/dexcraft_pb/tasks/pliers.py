"""Pliers: pick the pliers off their box, bring the jaws around the reference object, close them.

Task Description:
    Grasp a pair of sprung-open pliers lying on a 0.04 × 0.04 × 0.03 m box, move them so the reference object is
    between the jaws, and squeeze the handles shut.

Randomizations:
    - tool xy uniform in a 0.1 × 0.1 m square centred at (-0.1, 0) on the table; z-rotation in (-30°, 30°); the
      pliers lie on the box
    - goal xy in the same square, z-rotation in (-30°, 30°), y-rotation in (-60.0°, 0.0°), height 0.1–0.3 m above
      the tool's spawn height

Success Conditions:
    - the tool within 0.04 m and 30° of the goal pose, and
    - the jaws closed to at most the threshold angle (ToolSpec.threshold).

Episode Length:
    300 control steps (15 s at 20 Hz; the paper states none). The scripted expert's successful
    episodes on seeds 100000-100029 (100% success) take 102 steps on average and 115 at most, so the
    cap leaves a learned policy 2.9x the expert's time: room for a slower approach or a second try,
    without letting a policy that has stalled run on.
"""

from __future__ import annotations

from dexcraft_pb.registration import register_task
from dexcraft_pb.tasks.base import DexToolTask, Randomization


@register_task("pliers", max_episode_steps=300)
class PliersTask(DexToolTask):
    tool_name = "pliers"
    randomization = Randomization(goal_pitch=(-60.0, 0.0))
