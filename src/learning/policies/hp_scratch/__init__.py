"""``hp_scratch`` (paper Table 1, "HP-Scratch"): the hierarchy with both levels trained from scratch on the task.

High level: the dense-GMM sub-goal predictor (``dense_gmm``); low level: the goal-conditioned 3-D diffusion
policy (``goal_diffusion``). ``dexcraft train high|low --method hp_scratch`` trains ``RUN/high`` and ``RUN/low``;
``dexcraft eval --method hp_scratch --run RUN`` rolls out the pair.
"""

from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.hp_scratch.model import HierarchicalFactory
from learning.policies.registry import Method

METHOD = Method(name="hp_scratch", summary="hierarchy trained from scratch (dense-GMM high + goal diffusion low)",
                levels={"high": SubgoalPolicy, "low": GoalDiffusionPolicy}, actor=HierarchicalFactory)
