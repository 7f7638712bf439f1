"""The scene renderer of stored G2D-Pretrain frames: point clouds re-rendered from the recorded state.

Clouds are not stored by default (:mod:`~dexcraft_pb.pretrain.reader` gives the sizes); the renderer poses a
kinematic copy of the scene (hand, object, pedestal) from a frame's ``qpos`` and ``tool_pose`` and captures it
with the cameras, masks and sampling of the simulation.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.placement import Support, kinematic_hand
from dexcraft_pb.pretrain.recorder import palm_to_root
from dexcraft_pb.sim.cameras import DEFAULT_CAMERAS, PointCloudConfig, capture_pointcloud
from dexcraft_pb.sim.client import make_client
from dexcraft_pb.sim.pose import Pose


class SceneRenderer:
    """Re-renders the scene point cloud of stored frames: the same cameras, masks and sampling as
    :func:`dexcraft_pb.sim.cameras.scene_pointcloud`, on a kinematic copy of the scene (hand, object, pedestal)
    posed from the stored state.

    Args:
        root: the dataset folder (mesh objects are stored relative to it).
        config: point-cloud settings.
    """

    def __init__(self, root: str | Path, config: PointCloudConfig | None = None) -> None:
        self.root = Path(root)
        self.config = config or PointCloudConfig()
        self.client = make_client()
        self.client.setGravity(0, 0, 0)
        self.hand = kinematic_hand(self.client)
        self._hand_links = [*range(self.client.getNumJoints(self.hand.body)), -1]
        self._objects: dict[str, int] = {}
        self._support: tuple[str, int] | None = None

    def close(self) -> None:
        if self.client.isConnected():
            self.client.disconnect()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _object_body(self, spec: Mapping[str, Any]) -> int:
        key = json.dumps(spec, sort_keys=True)
        if key not in self._objects:
            body = GraspObject.from_spec(spec, self.root).load(self.client, Pose((0.0, 0.0, -5.0)), fixed=True)
            self._objects[key] = body
        return self._objects[key]

    def _support_body(self, support: Mapping[str, Any] | None) -> None:
        key = json.dumps(support, sort_keys=True)
        if self._support is not None and self._support[0] == key:
            return
        if self._support is not None:
            self.client.removeBody(self._support[1])
            self._support = None
        if support is not None:
            self._support = (key, Support.from_dict(support).load(self.client))

    def render(self, qpos: np.ndarray, tool_pose: np.ndarray, object_spec: Mapping[str, Any],
               support: Mapping[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
        """(F, N, 3) points and (F, N, 2) labels for F stored frames (qpos (F, 28), tool_pose (F, 7))."""
        body = self._object_body(object_spec)
        self._support_body(support)
        for other in self._objects.values():
            if other != body:
                self.client.resetBasePositionAndOrientation(other, [0.0, 0.0, -5.0], [0, 0, 0, 1])
        roots = palm_to_root(np.asarray(qpos))
        points, labels = [], []
        for root, q, tool in zip(roots, np.asarray(qpos), np.asarray(tool_pose), strict=True):
            base = Pose(tuple(root[:3]), tuple(root[3:])) * self.hand._base_inertial
            self.client.resetBasePositionAndOrientation(self.hand.body, base.p, base.q_xyzw)
            self.hand.reset_joints(np.asarray(q[6:], dtype=np.float64))
            self.client.resetBasePositionAndOrientation(body, tool[:3].tolist(), tool[3:].tolist())
            p, lab = capture_pointcloud(self.client, DEFAULT_CAMERAS, [body], self.hand.body, self._hand_links,
                                        self.config)
            points.append(p)
            labels.append(lab)
        return np.stack(points), np.stack(labels)
