"""A picture and a kinematics summary of both robots (the robot stage of ``dexcraft quickstart``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import torch

from dexcraft_pb.io import write_atomic
from dexcraft_pb.robots.joint_orders import LEAP_KEYPOINT_LINKS, SHADOW_KEYPOINT_LINKS
from dexcraft_pb.robots.keypoints import arm_hand_keypoints, shadow_keypoints, to_world
from dexcraft_pb.robots.shadow_floating import ShadowFloating
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.sim.client import make_client
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.render import render_rgb

SHADOW_SHOWCASE_POSE = Pose((-0.25, 0.3, 0.25), (0.0, 0.0, 0.0, 1.0))


def _table(client: Any) -> int:
    shape = client.createCollisionShape(client.GEOM_BOX, halfExtents=[0.5, 0.6, 0.01])
    visual = client.createVisualShape(client.GEOM_BOX, halfExtents=[0.5, 0.6, 0.01], rgbaColor=[0.55, 0.42, 0.3, 1])
    return client.createMultiBody(0.0, shape, visual, [-0.2, 0.0, -0.01])


def robot_showcase(out_dir: str | Path, width: int = 640, height: int = 480) -> dict[str, Any]:
    """Load xArm6+LEAP and the floating Shadow hand, write ``robots.png``, return a kinematics summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    client = make_client()
    try:
        _table(client)
        arm = XArm6Leap(client)
        shadow = ShadowFloating(client, SHADOW_SHOWCASE_POSE)
        client.setGravity(0, 0, 0)  # a still picture: nothing should sag while the camera renders
        for _ in range(5):
            arm.step(np.zeros(22))
        views = [
            render_rgb(client, eye=(0.35, -0.75, 0.6), target=(-0.3, 0.05, 0.2), width=width, height=height),
            render_rgb(client, eye=(-0.12, 0.0, 0.36), target=(-0.25, 0.3, 0.33), width=width, height=height),
        ]
        image = np.concatenate(views, axis=1)
        png = out_dir / "robots.png"
        tmp = png.with_suffix(".tmp.png")
        iio.imwrite(tmp, image)
        tmp.replace(png)

        qpos = arm.joint_positions()
        arm_fk = arm_hand_keypoints()
        kp_fk = arm_fk(torch.as_tensor(qpos[None], dtype=torch.float32))
        kp_world = to_world(kp_fk, torch.tensor(arm.base_link_pose().p), torch.tensor(arm.base_link_pose().q_xyzw))
        kp_sim = arm.link_positions(LEAP_KEYPOINT_LINKS)
        sh_fk = shadow_keypoints()(torch.zeros(1, 22))
        root = shadow.root_pose()
        sh_world = to_world(sh_fk, torch.tensor(root.p), torch.tensor(root.q_xyzw))
        sh_sim = shadow.link_positions(SHADOW_KEYPOINT_LINKS)
        summary = {
            "image": str(png),
            "xarm6_leap": {
                "dof": arm.n_joints,
                "tcp_rest_pose_xyz_xyzw": [round(float(v), 4) for v in arm.tcp_pose().as_array()],
                "keypoint_fk_vs_sim_max_err_m": float(np.abs(kp_world[0].numpy() - kp_sim).max()),
            },
            "shadow_floating": {
                "dof": shadow.n_joints,
                "root_pose_xyz_xyzw": [round(float(v), 4) for v in root.as_array()],
                "keypoint_fk_vs_sim_max_err_m": float(np.abs(sh_world[0].numpy() - sh_sim).max()),
            },
        }
        write_atomic(out_dir / "kinematics.json", json.dumps(summary, indent=2) + "\n")
        return summary
    finally:
        client.disconnect()
