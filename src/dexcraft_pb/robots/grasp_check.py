"""A fixed-cylinder scene for the LEAP hand: the hand closes on a static cylinder under its palm.

Used by ``dexcraft bench robot`` (steps/s in free motion and in contact) and by the controller tests (the
fingers stop at contact, no blow-up).
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.robots.xarm6_leap import XArm6Leap

# Finger targets of a power grasp, LEAP paper order: MCP flex ×3 + thumb CMC, MCP side ×3 + thumb axial,
# PIP ×3 + thumb MCP, DIP ×3 + thumb IP (rad). Targets lie beyond contact so the torque cap sets the grip.
POWER_GRASP_TARGETS = np.array([
    1.5, 1.5, 1.5, 1.8,
    0.0, 0.0, 0.0, 0.6,
    1.5, 1.5, 1.5, 0.8,
    1.3, 1.3, 1.3, 0.8,
])  # fmt: skip

# Cylinder axis along world y, under the palm of the robot at its rest pose (palm down, fingers along +x).
CYLINDER_CENTRE = (-0.345, -0.005, 0.131)
CYLINDER_RADIUS = 0.03
CYLINDER_LENGTH = 0.16


def add_fixed_cylinder(client: BulletClient) -> int:
    """A static (mass 0) cylinder lying along world y under the rest-pose fingers."""
    orientation = client.getQuaternionFromEuler([np.pi / 2, 0.0, 0.0])
    shape = client.createCollisionShape(pybullet.GEOM_CYLINDER, radius=CYLINDER_RADIUS, height=CYLINDER_LENGTH)
    visual = client.createVisualShape(pybullet.GEOM_CYLINDER, radius=CYLINDER_RADIUS, length=CYLINDER_LENGTH,
                                      rgbaColor=[0.8, 0.5, 0.2, 1.0])
    body = client.createMultiBody(0.0, shape, visual, CYLINDER_CENTRE, orientation)
    client.changeDynamics(body, -1, lateralFriction=1.0, frictionAnchor=1)
    return body


def close_hand_action(robot: XArm6Leap) -> np.ndarray:
    """A 22-D action that moves the finger targets towards the power grasp at the per-step bound."""
    action = np.zeros(22)
    action[6:] = np.clip(POWER_GRASP_TARGETS - robot.prev_target[6:], -robot.hand_delta.max_delta,
                         robot.hand_delta.max_delta)
    return action


def max_penetration(client: BulletClient, body_a: int, body_b: int) -> float:
    """Deepest penetration between two bodies, m (0 when they only touch or are apart)."""
    points = client.getContactPoints(bodyA=body_a, bodyB=body_b)
    return max([0.0] + [-pt[8] for pt in points])


def total_normal_force(client: BulletClient, body_a: int, body_b: int) -> float:
    return float(sum(pt[9] for pt in client.getContactPoints(bodyA=body_a, bodyB=body_b)))
