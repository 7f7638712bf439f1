"""Physics helpers for the tool tests: a table, stepping, and a contact "finger" probe.

Why a probe instead of ``applyExternalForce``: PyBullet clamps every velocity of a body to its
``maxJointVelocity`` right after integrating external forces, before contacts and motors are solved. On a
light lever (I ~ 1e-5 kg·m^2) an external force is then worth at most I·v_max/dt ~ 0.01 N·m, far below the
spring, so the joint would not move at all. Contact impulses are solved together with the spring motor and are
not clamped, which is also how a fingertip acts. The probe is a fixed multibody whose single joint is coaxial
with the tool's functional joint (or parallel to it, for prismatic joints) and carries a fingertip-mass sphere
that touches the functional point; its motor is force-capped, so the cap is the push the tool feels.
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import Joint, Link, Robot, Shape, Sphere
from dexcraft_pb.tools.loader import ToolHandle, load_robot
from dexcraft_pb.tools.spec import joint_motion

STEPS_PER_S = 240
FINGERTIP_MASS = 0.016  # LEAP index fingertip link (reference/robot_assets.md §1.3)
# The lighter's push surface is a 4 mm lip over the case edge: a small probe tip reaches under it.
PROBE_RADIUS = {"lighter": 0.0018}
DEFAULT_PROBE_RADIUS = 0.005


def add_table(client: BulletClient) -> int:
    """A static table whose top surface is world z = 0 (the project convention)."""
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(0.5, 0.5, 0.05))
    table = client.createMultiBody(0.0, shape, basePosition=(0.0, 0.0, -0.05))
    client.changeDynamics(table, -1, lateralFriction=0.5)
    return table


def step(client: BulletClient, seconds: float) -> None:
    for _ in range(round(seconds * STEPS_PER_S)):
        client.stepSimulation()


def make_probe(client: BulletClient, tool: ToolHandle, tip_mass: float = FINGERTIP_MASS) -> int:
    """A force-capped sphere resting against the tool's functional point, moving along that point's path."""
    spec = tool.spec
    radius = PROBE_RADIUS.get(spec.name, DEFAULT_PROBE_RADIUS)
    joint = spec.params.build().joint(spec.joint_name)
    frame_at_zero = tool.pose().matrix() @ joint_motion(joint, 0.0)
    centre = np.asarray(spec.functional_point_local) - np.asarray(spec.press_direction_local) * (
        radius + 5e-4
    )
    centre_xyz = (float(centre[0]), float(centre[1]), float(centre[2]))
    probe = Robot(
        "probe",
        [
            Link("probe_base", 0.01, (), inertia_diag=(1e-6, 1e-6, 1e-6)),
            Link("probe_tip", tip_mass, (Shape(Sphere(radius), xyz=centre_xyz),), com=centre_xyz),
        ],
        [Joint("probe_joint", joint.type, "probe_base", "probe_tip", axis=joint.axis, lower=-5.0, upper=5.0)],
    )
    body = load_robot(client, probe, Pose.from_matrix(frame_at_zero), fixed_base=True)
    # A finger-like approach speed: about 0.05 m/s at the contact either way.
    client.changeDynamics(body, 0, maxJointVelocity=1.0 if joint.type == "revolute" else 0.05)
    client.resetJointState(body, 0, tool.joint_position())
    client.setJointMotorControl2(body, 0, pybullet.POSITION_CONTROL, targetPosition=tool.joint_position())
    return body


def press(client: BulletClient, probe: int, tool: ToolHandle, effort: float) -> None:
    """Drive the probe past the tool's pressed end with at most ``effort`` (N·m or N)."""
    spec = tool.spec
    sign = 1.0 if spec.direction == ">=" else -1.0
    overshoot = 0.5 if spec.joint_type == "revolute" else 0.02
    client.setJointMotorControl2(
        probe,
        0,
        pybullet.POSITION_CONTROL,
        targetPosition=spec.pressed_end + sign * overshoot,
        force=effort,
        positionGain=0.05,
    )


def record(client: BulletClient, tool: ToolHandle, seconds: float) -> list[float]:
    """Step ``seconds`` of simulation and return the joint position after every step."""
    out = []
    for _ in range(round(seconds * STEPS_PER_S)):
        client.stepSimulation()
        out.append(tool.joint_position())
    return out
