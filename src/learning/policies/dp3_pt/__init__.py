"""``dp3_pt`` (paper Table 1, "DP3-PT"; §6.2, appendix C.1/C.3): DP3 pretrained on G2D-Pretrain, then fine-tuned.

The ``dp3`` baseline (the goal-diffusion low level with its goal keypoints zeroed, evaluated alone) in the
canonical hand space of ``hp_pretrain``, so it can start from a pretraining run: ``dexcraft pretrain --zero-goal
--data G2D_DIR --out PRETRAIN_RUN`` pretrains it (goals zeroed there too), ``dexcraft train low --method dp3_pt
--init-from PRETRAIN_RUN --transfer full`` fine-tunes it on the task's LEAP demos into ``RUN/low``, and
``dexcraft eval --method dp3_pt --run RUN`` rolls it out without a high level, its 28-D actions mapped back to LEAP.
"""

from learning.policies.dp3_pt.model import DP3PTFactory, DP3PTPolicy
from learning.policies.registry import Method

METHOD = Method(name="dp3_pt", summary="DP3 pretrained on G2D-Pretrain (goal zeroed there too) and fine-tuned",
                levels={"low": DP3PTPolicy}, actor=DP3PTFactory)
