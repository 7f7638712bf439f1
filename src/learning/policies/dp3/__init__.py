"""``dp3`` (paper Table 1, "DP3"; appendix C.1): end-to-end, the goal-conditioned low level with its goal zeroed.

The same network and training as HP-Scratch's low level, but its goal keypoints are always zero, so nothing
tells it where to go but the scene; evaluated alone, without a high level. ``dexcraft train low --method dp3``
trains ``RUN/low``; ``dexcraft eval --method dp3 --run RUN`` rolls it out.
"""

from learning.policies.dp3.model import DP3Factory, DP3Policy
from learning.policies.registry import Method

METHOD = Method(name="dp3", summary="end-to-end 3-D diffusion policy (the low level with its goal zeroed)",
                levels={"low": DP3Policy}, actor=DP3Factory)
