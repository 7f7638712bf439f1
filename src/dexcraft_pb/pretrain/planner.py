"""Approach planning for the floating Shadow hand: RRTConnect (OMPL) over the hand root's SE(3) pose.

The planned motion is the approach of a G2D-Pretrain trajectory (appendix C.3): from a random start pose to
the open hand aligned with the pre-grasp, the fingers held open. A pose is valid when the open hand, placed
there, keeps a margin from every obstacle (the object, its support, the table). Validity is answered by
PyBullet closest-point queries on a separate, kinematic planning client (:class:`HandCollisionChecker`): the
simulation that records the trajectory is never touched while planning.

Determinism: OMPL draws every random number from generators seeded by its global seed, which
:meth:`SE3Planner.plan` resets before building a fresh problem, and the search stops after a fixed number
of validity checks rather than after a time limit; so the same seed and scene give the same path on any
machine, under any load.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.pose import Pose

# OMPL's seed must be a non-zero unsigned 32-bit value.
_MAX_SEED = 2**31 - 1


@dataclass(frozen=True)
class PlannerConfig:
    """Attributes:
    low, high: position bounds of the hand root, m (world frame).
    range: RRTConnect's maximum tree-extension length (in OMPL's SE(3) distance: metres + radians).
    resolution: motion-checking step as a fraction of the space's maximum extent.
    max_checks: validity checks before the search gives up (the deterministic stand-in for a time limit).
    simplify: shorten the found path (vertex reduction), checked against the same validity function.
    """

    low: tuple[float, float, float] = (-0.8, -0.6, 0.0)
    high: tuple[float, float, float] = (0.4, 0.6, 0.7)
    range: float = 0.15
    resolution: float = 0.004
    max_checks: int = 20_000
    simplify: bool = True


@dataclass(frozen=True)
class PlanResult:
    """Attributes:
    path: waypoints from start to goal (both included), or None when no path was found.
    status: ``"direct"`` (the straight motion is free), ``"planned"``, ``"start_invalid"``,
        ``"goal_invalid"`` or ``"no_path"``.
    checks: validity checks spent.
    """

    path: list[Pose] | None
    status: str
    checks: int

    @property
    def ok(self) -> bool:
        return self.path is not None


def _to_state(state: object, pose: Pose) -> None:
    state.setXYZ(*pose.p)  # type: ignore[attr-defined]
    # OMPL treats a quaternion that is not unit to 1e-9 as out of bounds and then waits for a valid goal forever.
    quat = np.asarray(pose.q_xyzw, dtype=np.float64)
    quat = quat / np.linalg.norm(quat)
    rot = state.rotation()  # type: ignore[attr-defined]
    rot.x, rot.y, rot.z, rot.w = (float(v) for v in quat)


def _from_state(state: object) -> Pose:
    rot = state.rotation()  # type: ignore[attr-defined]
    quat = np.array([rot.x, rot.y, rot.z, rot.w], dtype=np.float64)
    quat /= np.linalg.norm(quat)
    return Pose((state.getX(), state.getY(), state.getZ()), tuple(float(v) for v in quat))  # type: ignore[attr-defined]


class SE3Planner:
    """RRTConnect over SE(3) poses with a Python validity function.

    Args:
        is_valid: ``is_valid(pose)`` for a candidate hand-root pose.
        config: bounds, range, resolution and check budget.
    """

    def __init__(self, is_valid: Callable[[Pose], bool], config: PlannerConfig | None = None) -> None:
        self.is_valid = is_valid
        self.config = config or PlannerConfig()

    def plan(self, start: Pose, goal: Pose, seed: int) -> PlanResult:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        config = self.config
        # Quiet: re-seeding after the first plan of a process logs an error although it works as intended.
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
        ou.RNG.setSeed(int(seed) % _MAX_SEED + 1)
        checks = 0

        def valid(state: object) -> bool:
            nonlocal checks
            checks += 1
            return bool(self.is_valid(_from_state(state)))

        if not self.is_valid(start):
            return PlanResult(None, "start_invalid", 1)
        if not self.is_valid(goal):
            return PlanResult(None, "goal_invalid", 2)

        space = ob.SE3StateSpace()
        bounds = ob.RealVectorBounds(3)
        for axis in range(3):
            bounds.setLow(axis, float(min(config.low[axis], start.p[axis], goal.p[axis])))
            bounds.setHigh(axis, float(max(config.high[axis], start.p[axis], goal.p[axis])))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        setup.setStateValidityChecker(valid)
        info = setup.getSpaceInformation()
        info.setStateValidityCheckingResolution(config.resolution)
        start_state, goal_state = space.allocState(), space.allocState()
        _to_state(start_state, start)
        _to_state(goal_state, goal)
        setup.setStartAndGoalStates(start_state, goal_state)
        planner = og.RRTConnect(info)
        planner.setRange(config.range)
        setup.setPlanner(planner)
        setup.setup()
        # Most approaches are free in a straight line: take it, and keep the path clean of detours.
        if info.checkMotion(start_state, goal_state):
            return PlanResult([start, goal], "direct", checks + 2)
        polls = 0

        def stop() -> bool:
            # The check budget ends a normal search; the poll budget ends one that stopped checking states.
            nonlocal polls
            polls += 1
            return checks >= config.max_checks or polls >= 50 * config.max_checks

        solved = setup.solve(ob.PlannerTerminationCondition(stop))
        if not setup.haveExactSolutionPath() or "Exact" not in str(solved):
            return PlanResult(None, "no_path", checks + 2)
        path = setup.getSolutionPath()
        if config.simplify:
            simplifier = og.PathSimplifier(info)
            simplifier.reduceVertices(path)
            _align_rotations(info, space, path, start, goal)
            simplifier.reduceVertices(path)
            simplifier.collapseCloseVertices(path)
        poses = [_from_state(path.getState(k)) for k in range(path.getStateCount())]
        poses[0], poses[-1] = start, goal  # exact end points, not their float round trip through OMPL
        return PlanResult(poses, "planned", checks + 2)


def _align_rotations(info: object, space: object, path: object, start: Pose, goal: Pose) -> None:
    """Give each interior waypoint the start-to-goal slerp orientation where the motions stay valid.

    RRTConnect samples orientations uniformly, so a found path turns the hand through arbitrary angles on the
    way; the detour is usually needed for the position only.
    """
    from scipy.spatial.transform import Rotation, Slerp

    count = path.getStateCount()  # type: ignore[attr-defined]
    if count < 3:
        return
    points = np.array([_from_state(path.getState(k)).p for k in range(count)])  # type: ignore[attr-defined]
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    fraction = np.concatenate([[0.0], np.cumsum(steps)]) / max(float(steps.sum()), 1e-9)
    slerp = Slerp([0.0, 1.0], Rotation.from_quat([start.q_xyzw, goal.q_xyzw]))
    candidate = space.allocState()  # type: ignore[attr-defined]
    for k in range(1, count - 1):
        state = path.getState(k)  # type: ignore[attr-defined]
        quat = slerp([fraction[k]]).as_quat()[0]
        _to_state(candidate, Pose(tuple(points[k]), tuple(float(v) for v in quat)))
        if (info.isValid(candidate) and info.checkMotion(path.getState(k - 1), candidate)  # type: ignore[attr-defined]
                and info.checkMotion(candidate, path.getState(k + 1))):  # type: ignore[attr-defined]
            space.copyState(state, candidate)  # type: ignore[attr-defined]


class HandCollisionChecker:
    """Validity of hand-root poses from PyBullet closest-point queries on a kinematic planning client.

    Args:
        client: the planning client (not the simulation that records the trajectory).
        hand_body: the hand body in that client, its joints already set (open fingers for the approach).
        obstacles: body ids the hand must keep ``margin`` away from.
        margin: clearance, m.
        root_offset: the hand body's base (centre-of-mass) frame in the hand-root frame; PyBullet places a
            body by its base frame.
    """

    def __init__(self, client: BulletClient, hand_body: int, obstacles: Sequence[int], margin: float = 0.005,
                 root_offset: Pose | None = None) -> None:
        self.client = client
        self.hand_body = hand_body
        self.obstacles = tuple(obstacles)
        self.margin = margin
        self.root_offset = root_offset or Pose((0.0, 0.0, 0.0))
        self.checks = 0

    def place(self, root: Pose) -> None:
        # PyBullet's own compose: Pose's matrix round trip through scipy cost more than the collision query.
        pos, quat = self.client.multiplyTransforms(root.p, root.q_xyzw, self.root_offset.p, self.root_offset.q_xyzw)
        self.client.resetBasePositionAndOrientation(self.hand_body, pos, quat)

    def clearance(self, root: Pose, obstacles: Sequence[int] | None = None, reach: float = 0.05) -> float:
        """Smallest distance from the hand at ``root`` to the obstacles, m (capped at ``reach``)."""
        self.place(root)
        best = reach
        for body in self.obstacles if obstacles is None else obstacles:
            for point in self.client.getClosestPoints(self.hand_body, body, reach):
                best = min(best, float(point[8]))
        return best

    def __call__(self, root: Pose) -> bool:
        self.checks += 1
        self.place(root)
        return all(not self.client.getClosestPoints(self.hand_body, body, self.margin) for body in self.obstacles)


def path_length(path: Sequence[Pose]) -> tuple[float, float]:
    """(translation m, rotation rad) summed over the path's segments."""
    from scipy.spatial.transform import Rotation

    trans = rot = 0.0
    for a, b in itertools.pairwise(path):
        trans += float(np.linalg.norm(np.subtract(b.p, a.p)))
        rel = Rotation.from_quat(b.q_xyzw) * Rotation.from_quat(a.q_xyzw).inv()
        rot += float(np.linalg.norm(rel.as_rotvec()))
    return trans, rot
