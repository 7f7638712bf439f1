"""``hp_pretrain`` (paper Table 1, "Ours"): the hierarchy with its low level pretrained on G2D-Pretrain.

High level: the dense-GMM sub-goal predictor, trained on the task demos as in ``hp_scratch``. Low level: the
goal-conditioned diffusion policy in the canonical hand space (28-D actions, ``dexcraft_pb.robots.canonical``),
pretrained by ``dexcraft pretrain --data G2D_DIR --out PRETRAIN_RUN`` and fine-tuned by ``dexcraft train low
--method hp_pretrain --init-from PRETRAIN_RUN --transfer full|encoder``; LEAP demos are embedded into the
canonical space for the loss and the low level's actions are mapped back to LEAP at rollout.
"""

from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.hp_pretrain.low import CanonicalDiffusionPolicy
from learning.policies.hp_pretrain.model import PretrainedHierarchicalFactory
from learning.policies.registry import Method

METHOD = Method(name="hp_pretrain", summary="hierarchy with a G2D-pretrained canonical low level (paper: Ours)",
                levels={"high": SubgoalPolicy, "low": CanonicalDiffusionPolicy}, actor=PretrainedHierarchicalFactory)
