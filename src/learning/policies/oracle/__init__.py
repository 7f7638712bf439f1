"""``oracle`` (paper appendix D.3): the low level fed ground-truth sub-goals from demonstrations, no high level.

The sub-goals are the stage-end hand keypoints of the demo recorded from the same seed as the episode (collect
expert demos from the evaluation seeds); the low level is a trained ``RUN/low`` (e.g. HP-Scratch's).
It moves to the next sub-goal once the end-effector reaches the current one (the paper's rule; ``--oracle-rule
stage`` also follows the task's stage signal). ``dexcraft eval --method oracle --run RUN --oracle DEMOS``.
"""

from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.oracle.model import OracleFactory
from learning.policies.registry import Method

METHOD = Method(name="oracle", summary="a trained low level fed the demos' ground-truth sub-goals",
                levels={"low": GoalDiffusionPolicy}, actor=OracleFactory)
