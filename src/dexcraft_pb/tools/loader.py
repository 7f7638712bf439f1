"""Load tools (and any generated ``Robot``) into a PyBullet client with the project's contact settings.

URDF files are written to a cache folder under a content-hashed name: two processes building the same variant
write the same bytes to the same name through an atomic rename, and different variants never share a name, so
pool workers cannot race (reference/pybullet_grasping.md pitfall 11) and PyBullet's file cache stays correct.

Spring policy: the return spring is a PyBullet joint motor, and PyBullet keeps a motor's target and force
until they are changed, so ``load_tool`` sets it **once**. ``ToolHandle.apply_spring()`` re-applies the same
settings; call it only after something else drove the joint motor (a test, a teleop tool), never per step.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.io import write_atomic
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import Robot, robot_to_urdf
from dexcraft_pb.tools.registry import resolve_spec
from dexcraft_pb.tools.spec import (
    TOOL_LATERAL_FRICTION,
    TOOL_ROLLING_FRICTION,
    TOOL_SPINNING_FRICTION,
    ToolParams,
    ToolSpec,
)

CACHE_ENV = "DEXCRAFT_PB_CACHE"


def default_cache_dir() -> Path:
    """``$DEXCRAFT_PB_CACHE``, else ``$XDG_CACHE_HOME/dexcraft_pb/urdf`` (``~/.cache`` when unset)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "dexcraft_pb" / "urdf"


def urdf_file(robot: Robot, cache_dir: str | os.PathLike[str] | None = None) -> Path:
    """The URDF of ``robot`` on disk, written once as ``<name>-<sha256 prefix>.urdf`` in the cache folder."""
    text = robot_to_urdf(robot)
    name = f"{robot.name}-{hashlib.sha256(text.encode('utf-8')).hexdigest()[:16]}.urdf"
    path = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / name
    if path.is_file():
        return path
    try:
        return write_atomic(path, text)
    except OSError:
        if cache_dir is not None:
            raise  # an explicit folder that cannot be written is the caller's error
    # A read-only home (some CI sandboxes) must not stop a simulation: fall back to the temp folder.
    fallback = Path(tempfile.gettempdir()) / f"dexcraft_pb-{os.getuid()}" / "urdf" / name
    return fallback if fallback.is_file() else write_atomic(fallback, text)


def load_robot(
    client: BulletClient,
    robot: Robot,
    pose: Pose,
    *,
    fixed_base: bool = False,
    self_collision: bool = False,
    cache_dir: str | os.PathLike[str] | None = None,
) -> int:
    """Load a generated ``Robot`` with inertias from the file and the tool contact settings on every link.

    ``pose`` places the URDF base-link frame (not the centre of mass). ``self_collision`` lets the links of
    the body collide with each other, parent and child included (the tools' physical stops need it).
    """
    # Implicit cylinders are exact; PyBullet's default tessellated hulls grow every cylinder by a 1 mm margin,
    # which would close the designed 1 mm clearances between a tool's parts.
    flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_USE_IMPLICIT_CYLINDER
    if self_collision:
        flags |= pybullet.URDF_USE_SELF_COLLISION | pybullet.URDF_USE_SELF_COLLISION_INCLUDE_PARENT
    body = client.loadURDF(
        str(urdf_file(robot, cache_dir)),
        basePosition=pose.p,
        baseOrientation=pose.q_xyzw,
        useFixedBase=fixed_base,
        flags=flags,
    )
    for link in range(-1, client.getNumJoints(body)):
        client.changeDynamics(
            body,
            link,
            lateralFriction=TOOL_LATERAL_FRICTION,
            spinningFriction=TOOL_SPINNING_FRICTION,
            rollingFriction=TOOL_ROLLING_FRICTION,
            frictionAnchor=1,
        )
    return body


def link_indices(client: BulletClient, body: int) -> dict[str, int]:
    """URDF link name -> PyBullet link index (the base link is -1)."""
    ids = {client.getBodyInfo(body)[0].decode(): -1}
    for j in range(client.getNumJoints(body)):
        ids[client.getJointInfo(body, j)[12].decode()] = j
    return ids


def joint_index(client: BulletClient, body: int, joint_name: str) -> int:
    """PyBullet index of the joint called ``joint_name`` (joints are mapped by name, never by index)."""
    for j in range(client.getNumJoints(body)):
        if client.getJointInfo(body, j)[1].decode() == joint_name:
            return j
    raise KeyError(f"body {body} has no joint {joint_name!r}")


def base_frame_pose(client: BulletClient, body: int) -> Pose:
    """The URDF base-link frame in the world (PyBullet reports the base's centre-of-mass frame)."""
    com_p, com_q = client.getBasePositionAndOrientation(body)
    local_p, local_q = client.getDynamicsInfo(body, -1)[3:5]
    inv_p, inv_q = client.invertTransform(local_p, local_q)
    p, q = client.multiplyTransforms(com_p, com_q, inv_p, inv_q)
    return Pose(tuple(p), tuple(q))


def reset_base_frame(client: BulletClient, body: int, pose: Pose) -> None:
    """Teleport the URDF base-link frame to ``pose`` at zero velocity (episode initialisation only)."""
    local_p, local_q = client.getDynamicsInfo(body, -1)[3:5]
    p, q = client.multiplyTransforms(pose.p, pose.q_xyzw, local_p, local_q)
    client.resetBasePositionAndOrientation(body, p, q)
    client.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass
class ToolHandle:
    """A loaded tool: its body, its functional joint and the spec it was built from.

    Attributes:
        client: the PyBullet client the tool lives in.
        body_id: PyBullet body id.
        spec: the tool's ``ToolSpec``.
        joint_index: PyBullet index of the functional joint (also the moving link's index).
        link_ids: URDF link name -> PyBullet link index (base link = -1).
    """

    client: BulletClient
    body_id: int
    spec: ToolSpec
    joint_index: int
    link_ids: dict[str, int] = field(default_factory=dict)

    def joint_position(self) -> float:
        """Functional joint position (rad or m)."""
        return float(self.client.getJointState(self.body_id, self.joint_index)[0])

    def joint_velocity(self) -> float:
        return float(self.client.getJointState(self.body_id, self.joint_index)[1])

    def is_triggered(self) -> bool:
        """Whether the functional joint is past the spec's success threshold now."""
        return self.spec.is_triggered(self.joint_position())

    def pose(self) -> Pose:
        """The tool frame (URDF base-link frame) in the world."""
        return base_frame_pose(self.client, self.body_id)

    def link_pose(self, link_name: str) -> Pose:
        """A link's URDF frame in the world."""
        index = self.link_ids[link_name]
        if index == -1:
            return self.pose()
        state = self.client.getLinkState(self.body_id, index, computeForwardKinematics=True)
        return Pose(tuple(state[4]), tuple(state[5]))

    def functional_point_world(self) -> tuple[np.ndarray, np.ndarray]:
        """(point (3,), push direction (3,)) where a finger presses, in the world, at the current joint."""
        frame = self.link_pose(self.spec.moving_link).matrix()
        point = frame[:3, :3] @ np.asarray(self.spec.functional_point_local) + frame[:3, 3]
        return point, frame[:3, :3] @ np.asarray(self.spec.press_direction_local)

    def apply_spring(self) -> None:
        """(Re)apply the return-spring motor and the velocity cap; the module note says when to call it."""
        spring = self.spec.spring
        self.client.changeDynamics(self.body_id, self.joint_index, maxJointVelocity=spring.max_joint_velocity)
        self.client.setJointMotorControl2(
            self.body_id,
            self.joint_index,
            pybullet.POSITION_CONTROL,
            targetPosition=spring.target,
            targetVelocity=0.0,
            force=spring.max_force,
            positionGain=spring.position_gain,
            velocityGain=spring.velocity_gain,
        )

    def reset(self, pose: Pose, joint_position: float | None = None) -> None:
        """Place the tool at ``pose`` with the joint at ``joint_position`` (default: rest), at zero velocity.

        For episode initialisation only: the physics rules forbid moving a tool this way mid-episode.
        """
        reset_base_frame(self.client, self.body_id, pose)
        q = self.spec.rest if joint_position is None else joint_position
        self.client.resetJointState(self.body_id, self.joint_index, q, 0.0)

    def total_mass(self) -> float:
        return sum(self.client.getDynamicsInfo(self.body_id, i)[0] for i in self.link_ids.values())


def load_tool(
    client: BulletClient,
    spec_or_params: str | ToolParams | ToolSpec,
    base_pose: Pose,
    *,
    fixed_base: bool = False,
    joint_position: float | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> ToolHandle:
    """Load a tool at ``base_pose`` (its tool frame) with the spring set, and return its handle.

    The tool is a free body unless ``fixed_base``; its links collide with each other so the physical stops
    work; every link gets lateral friction 1.0, spinning friction 0.005 and a friction anchor; the joint gets
    ``maxJointVelocity`` and starts at ``joint_position`` (default: rest).
    """
    spec = resolve_spec(spec_or_params)
    robot = spec.params.build()
    body = load_robot(
        client, robot, base_pose, fixed_base=fixed_base, self_collision=True, cache_dir=cache_dir
    )
    handle = ToolHandle(
        client=client,
        body_id=body,
        spec=spec,
        joint_index=joint_index(client, body, spec.joint_name),
        link_ids=link_indices(client, body),
    )
    q = spec.rest if joint_position is None else joint_position
    client.resetJointState(body, handle.joint_index, q, 0.0)
    handle.apply_spring()
    return handle
