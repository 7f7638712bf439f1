"""``hp_graspxl`` (paper Table 1, "GraspXL-PT"; appendix C.2-C.3): the hierarchy with its low level pretrained on
a GraspXL-style source and fine-tuned with encoder-only transfer.

Everything is ``hp_pretrain``'s (the dense-GMM high level, the canonical 28-D low level, its evaluation) except
the fine-tuning default: ``dexcraft train low --method hp_graspxl --init-from RUN`` loads only the pretrained
observation encoder and re-initialises the diffusion decoder (``--transfer encoder``), the protocol the paper
uses for GraspXL because its decoder stays tied to the Allegro grasping distribution. ``--transfer full`` still
works when asked for; either way the run's meta records ``init_from.transfer``. The pretraining run comes from
``dexcraft pretrain --data DIR`` on a folder made by ``pretrain-data convert-graspxl`` (GraspXL's own files) or
``pretrain-data generate --source graspxl-style`` (the offline stand-in).
"""

from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.hp_graspxl.low import EncoderTransferDiffusionPolicy
from learning.policies.hp_pretrain.model import PretrainedHierarchicalFactory
from learning.policies.registry import Method

METHOD = Method(name="hp_graspxl", summary="hierarchy with a GraspXL-style pretrained low level, encoder-only "
                                           "transfer (paper: GraspXL-PT)",
                levels={"high": SubgoalPolicy, "low": EncoderTransferDiffusionPolicy},
                actor=PretrainedHierarchicalFactory)
