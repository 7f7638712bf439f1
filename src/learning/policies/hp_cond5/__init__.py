"""``hp_cond5`` (paper appendix D.1, "Cond-5"): the HP-Scratch hierarchy with both levels on 5 hand keypoints.

The 5 keypoints are the palm and the four fingertips, where Cond-16 (every other method) has one per hand link.
Links: ``palm_lower`` and the fixed fingertip frames ``index_tip_head``, ``middle_tip_head``, ``ring_tip_head``,
``thumb_tip_head`` (``dexcraft_pb.robots.joint_orders.LEAP_KEYPOINT_LINKS_5``). Only the palm is among the 16
stored keypoints (the 16 hold the distal links' origins, at the last joint, not the tips), so the 5 are computed
by forward kinematics (pytorch-kinematics, the project's keypoint FK) of the recorded 22-D ``qpos`` at the robot's
base pose, for demos and observations alike (``learning.data.cond5``): nothing is re-collected.

The same 5 links everywhere: the high level reads the 5 current keypoints (beside the scene cloud, whose hand
points are unchanged) and predicts 5 sub-goal keypoints; the low level is conditioned on 5 current and 5 goal
keypoints; its training sub-goals are the 5 keypoints at the sub-goal frames, cut by the dataset's own sub-goal
rule. Networks, presets (laptop, paper) and training are HP-Scratch's; only K differs. ``dexcraft train
high|low --method hp_cond5`` trains ``RUN/high`` and ``RUN/low``; ``dexcraft eval --method hp_cond5 --run RUN``
rolls out the pair. Its levels are of their own kinds (``cond5_high``, ``cond5_low``): an HP-Scratch run is not
evaluated as Cond-5, nor the other way round.
"""

from learning.policies.hp_cond5.model import Cond5DiffusionPolicy, Cond5Factory, Cond5SubgoalPolicy
from learning.policies.registry import Method

METHOD = Method(name="hp_cond5", summary="the HP-Scratch hierarchy on 5 keypoints (palm + 4 fingertips; Cond-5)",
                levels={"high": Cond5SubgoalPolicy, "low": Cond5DiffusionPolicy}, actor=Cond5Factory)
