"""Robots: URDF parameter tables, joint orders, controllers and keypoints.

- ``joint_orders``: every joint order, the LEAP->Shadow adapter slots and the keypoint links (defined once).
- ``leap_model``, ``xarm6_model``, ``shadow_model``: parameter tables -> URDF descriptions (``urdf_gen``).
- ``xarm6_leap.XArm6Leap``, ``shadow_floating.ShadowFloating``: the simulated robots and their controllers.
- ``keypoints``: batched torch FK of the 16 (or 5) hand keypoints.
- ``leap_fingers``: numpy LEAP finger kinematics for planning (chains, target slots, pads, FK, pad and point IK).
- ``adapter``: LEAP <-> canonical Shadow action/state mapping.
"""
