"""``dp`` (paper Table 1, "DP"; appendix C.1): the image-based Diffusion Policy baseline, flat and from scratch.

Two fixed RGB camera views (the env's cameras, ``image_0`` and ``image_1``: ``rgb`` in the demo sets) and the
robot state go through one ResNet-18 (GroupNorm) per view into the global FiLM condition of a 1-D UNet, which
denoises a 16-step action chunk; 8 actions are executed. No sub-goals, no pretraining. ``dexcraft train low
--method dp`` trains ``RUN/low`` on a demo set with images (``dexcraft demos reobserve SRC --out DIR --obs rgb``
adds them); ``dexcraft eval --method dp --run RUN`` rolls it out on rendered images.
"""

from learning.policies.dp.model import DPFactory, DPPolicy
from learning.policies.registry import Method

METHOD = Method(name="dp", summary="image diffusion policy (ResNet-18 per camera view + state, no sub-goals)",
                levels={"low": DPPolicy}, actor=DPFactory, obs_mode="rgb")
