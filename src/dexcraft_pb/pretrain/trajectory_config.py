"""The settings of one G2D-Pretrain trajectory: motion speeds, scene layout, physics filter, approach planner.

:class:`TrajectoryConfig` is everything that decides a trajectory besides its grasp and its seed; a dataset
folder records it (``to_dict``) and a resumed run must repeat it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from dexcraft_pb.pretrain.planner import PlannerConfig


@dataclass(frozen=True)
class MotionConfig:
    """Speeds and durations, per 20 Hz control step.

    Every interpolated motion follows the same time profile: a cosine ramp up over ``ramp`` of its steps, a
    constant cruise, a cosine ramp down (zero velocity at both ends). Speeds are the cruise (peak) values;
    they stay below the action bounds (0.1 m, 0.1 rad per step), so no action is ever clipped.

    Attributes:
        approach_speed: palm translation per step on the planned approach, m.
        turn_speed: rotation per step, rad.
        finger_speed: joint-target change per step, rad.
        grasp_speed: palm translation per step between the pre-grasp rows and the grasp, m.
        lift_speed: palm translation per step of the first, straight lift, m (gentle: the grip has just
            closed and a hard pull-up shakes the object out of it).
        carry_speed: palm translation per step while carrying the object to the final pose, m.
        ramp: fraction of a motion's steps spent speeding up (and again slowing down).
        min_segment_steps: fewest steps of a motion that moves at all (one that moves nothing is skipped).
        lift_height: the straight lift before the translation, m.
        settle_steps: unrecorded steps at the start (the object comes to rest on its pedestal).
        grip_steps: steps holding the squeeze before the lift (the finger motors catch up with their targets).
        hold_steps: steps holding still at the end of the trajectory.
    """

    approach_speed: float = 0.04
    turn_speed: float = 0.095
    finger_speed: float = 0.095
    grasp_speed: float = 0.015
    lift_speed: float = 0.01
    carry_speed: float = 0.03
    ramp: float = 0.2
    min_segment_steps: int = 4
    lift_height: float = 0.06
    settle_steps: int = 8
    grip_steps: int = 3
    hold_steps: int = 3


@dataclass(frozen=True)
class SceneConfig:
    """Random scene layout (world frame, metres; the table top is z = 0).

    Attributes:
        object_low, object_high: range of the object's xy position.
        support_height: range of the pedestal height (the object's resting height); raised where the grasp
            reaches below the object, up to ``max_support_height``, so the hand keeps ``table_clearance``
            above the table.
        pedestal_radius: the preferred (largest) pedestal radius, m; see
            :data:`~dexcraft_pb.pretrain.placement.PEDESTAL_RADII`.
        support_candidates: distinct resting poses tried before the grasp is rejected for support collision.
        support_clearance: clearance between the hand at the grasp key frames and the support, m.
        start_low, start_high: range of the random start root position (the paper repo's ranges).
        rest_probability: chance that the start is the fixed rest pose instead.
        start_tries: random start poses tried before giving up.
        end_low, end_high: range of the final root position; its height is at least ``min_end_rise`` above
            the squeeze.
        min_end_rise: m.
    """

    object_low: tuple[float, float] = (-0.35, -0.20)
    object_high: tuple[float, float] = (-0.05, 0.20)
    support_height: tuple[float, float] = (0.08, 0.18)
    max_support_height: float = 0.30
    table_clearance: float = 0.01
    pedestal_radius: float = 0.025
    support_candidates: int = 8
    support_clearance: float = 0.002
    start_low: tuple[float, float, float] = (-0.6, -0.35, 0.10)
    start_high: tuple[float, float, float] = (0.2, 0.35, 0.30)
    rest_probability: float = 0.1
    start_tries: int = 30
    end_low: tuple[float, float, float] = (-0.6, -0.35, 0.30)
    end_high: tuple[float, float, float] = (0.2, 0.35, 0.50)
    min_end_rise: float = 0.10


@dataclass(frozen=True)
class FilterConfig:
    """Attributes:
    min_lift: the object's final height above its start, m.
    max_slip: the object's displacement in the palm frame between the squeeze and the end, m.
    min_fingers: fingers touching the object at the end.
    max_disturbance: approach-only: how far the object may have moved by the end, m (closing fingers pull
        it a few centimetres into the hand; a knocked-off object moves much further or drops).
    contact_distance: a contact point counts when its distance is at most this, m.
    """

    min_lift: float = 0.05
    max_slip: float = 0.03
    min_fingers: int = 2
    max_disturbance: float = 0.08
    contact_distance: float = 0.001


@dataclass(frozen=True)
class TrajectoryConfig:
    """Everything that decides a trajectory besides its grasp and its seed."""

    motion: MotionConfig = field(default_factory=MotionConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(resolution=0.003))
    approach_only: bool = False
    store_pointcloud: bool = False  # render and keep float16 clouds per step (sizes: see the reader module)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrajectoryConfig:
        def tupled(values: Mapping[str, Any]) -> dict[str, Any]:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}

        return cls(MotionConfig(**tupled(data["motion"])), SceneConfig(**tupled(data["scene"])),
                   FilterConfig(**tupled(data["filter"])), PlannerConfig(**tupled(data["planner"])),
                   bool(data["approach_only"]), bool(data.get("store_pointcloud", False)))
