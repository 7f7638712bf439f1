from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.errors import ActionError, UnknownNameError
from dexcraft_pb.keys import Stage, observation_keys
from dexcraft_pb.registration import make, task_names
from dexcraft_pb.tasks import TASK_NAMES

ALL_TASKS = list(TASK_NAMES)


def test_registry_lists_the_six_tasks():
    assert task_names() == ("spray_bottle", "lighter", "dispenser", "pliers", "stapler", "pen")
    with pytest.raises(UnknownNameError, match="spray_bottle"):
        make("teapot")


@pytest.mark.parametrize("task", ALL_TASKS)
def test_observations_match_the_contract(task):
    with make(task, obs_mode="pointcloud") as env:
        obs, info = env.reset(seed=3)
        for name, spec in observation_keys("pointcloud").items():
            assert obs[name].shape == spec.shape and obs[name].dtype == spec.dtype, name
        assert not info["success"] and info["stage"] == 0
        # Point cloud: 1024 object/hand points, no table or arm points; object points lie on the tool or on the
        # reference object.
        labels = obs["point_labels"]
        assert np.all(labels.sum(-1) == 1)
        object_points = obs["pointcloud"][labels[:, 0] == 1]
        lo, hi = _tool_aabb(env)
        ref_lo, ref_hi = (np.asarray(v) for v in env.client.getAABB(env.reference_body))
        on_tool = np.all((object_points >= lo - 0.006) & (object_points <= hi + 0.006), axis=1)
        on_reference = np.all((object_points >= ref_lo - 0.006) & (object_points <= ref_hi + 0.006), axis=1)
        assert np.all(on_tool | on_reference)
        tool_points = object_points[on_tool]
        assert len(tool_points) >= 20
        span = tool_points.max(0) - tool_points.min(0)
        assert np.all(span >= 0.4 * (hi - lo) - 0.004)  # covers the tool, not one corner of it
        assert np.all(tool_points[:, 2] >= 0.01)  # nothing from the table surface


@pytest.mark.parametrize("task", ALL_TASKS)
def test_the_reference_object_is_in_the_cloud(task):
    # The goal is observed through the reference object placed relative to it (the ghost stays hidden).
    with make(task, obs_mode="pointcloud") as env:
        for seed in range(2):
            obs, _ = env.reset(seed=seed)
            objects = obs["pointcloud"][obs["point_labels"][:, 0] == 1]
            lo, hi = (np.asarray(v) for v in env.client.getAABB(env.reference_body))
            on_reference = np.all((objects >= lo - 0.003) & (objects <= hi + 0.003), axis=1)
            assert on_reference.sum() >= 20, (task, seed, int(on_reference.sum()))


def _tool_aabb(env) -> tuple[np.ndarray, np.ndarray]:
    body = env.tool.body_id
    boxes = [env.client.getAABB(body, link) for link in range(-1, env.client.getNumJoints(body))]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


@pytest.mark.parametrize("task", ALL_TASKS)
def test_zero_and_random_policies_fail_quickly(task):
    rng = np.random.default_rng(0)
    with make(task, max_episode_steps=40) as env:
        for policy in ("zero", "random"):
            for seed in range(2):
                env.reset(seed=seed)
                while True:
                    action = np.zeros(22) if policy == "zero" else rng.uniform(-0.1, 0.1, size=22)
                    _, _, terminated, truncated, info = env.step(action)
                    if terminated or truncated:
                        break
                assert not info["success"]


@pytest.mark.slow
@pytest.mark.parametrize("task", ALL_TASKS)
def test_zero_and_random_policies_never_succeed_in_20_episodes(task):
    rng = np.random.default_rng(1)
    with make(task) as env:
        for policy in ("zero", "random"):
            successes = 0
            for seed in range(20):
                env.reset(seed=seed)
                while True:
                    action = np.zeros(22) if policy == "zero" else rng.uniform(-0.1, 0.1, size=22)
                    _, _, terminated, truncated, info = env.step(action)
                    if terminated or truncated:
                        break
                successes += info["success"]
            assert successes == 0, policy


@pytest.mark.parametrize("task", ["spray_bottle", "pen"])
def test_same_seed_same_observations(task):
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(5)
        with make(task, obs_mode="pointcloud") as env:
            obs, _ = env.reset(seed=11)
            seq = [np.concatenate([v.ravel() for v in obs.values()])]
            for _ in range(15):
                obs, *_ = env.step(rng.uniform(-0.05, 0.05, size=22))
                seq.append(np.concatenate([v.ravel() for v in obs.values()]))
            runs.append(np.stack(seq))
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("task", ALL_TASKS)
def test_physics_is_honest(task):
    with make(task) as env:
        env.reset(seed=0)
        masses = [env.client.getDynamicsInfo(env.tool.body_id, link)[0]
                  for link in range(-1, env.client.getNumJoints(env.tool.body_id))]
        rng = np.random.default_rng(2)
        for _ in range(20):
            env.step(rng.uniform(-0.1, 0.1, size=22))
        # No constraint anywhere (hand-tool links would be the only reason to have one) ...
        assert env.client.getNumConstraints() == 0
        # ... the tool's masses are its URDF's, gravity is untouched.
        after = [env.client.getDynamicsInfo(env.tool.body_id, link)[0]
                 for link in range(-1, env.client.getNumJoints(env.tool.body_id))]
        assert after == masses and abs(sum(masses) - env.spec.mass) < 1e-6
        assert env.client.getPhysicsEngineParameters()["gravityAccelerationZ"] == pytest.approx(-9.81)


@pytest.mark.parametrize("bad", [np.zeros(6), np.full(22, np.inf)])
def test_bad_actions_raise(bad):
    with make("lighter") as env:
        env.reset(seed=0)
        with pytest.raises(ActionError, match=r"\(22,\)"):
            env.step(bad)


def test_goal_ghost_is_invisible_to_observations():
    from dexcraft_pb.sim.cameras import DEFAULT_CAMERAS, capture

    with make("dispenser", obs_mode="rgb") as env:
        obs, _ = env.reset(seed=4)
        ghost = env.ghost.body_id
        for link in range(-1, env.client.getNumJoints(ghost)):
            assert len(env.client.getCollisionShapeData(ghost, link)) == 0
        with_ghost = np.stack([capture(env.client, cam).rgb.transpose(2, 0, 1) for cam in DEFAULT_CAMERAS])
        assert np.any(with_ghost != obs["rgb"])  # the ghost is in view of the cameras ...
        assert np.array_equal(env.observe()["rgb"], obs["rgb"])  # ... yet observations never contain it


def test_same_seed_bitwise_identical_observations_under_the_expert():
    from dexcraft_pb.experts import expert_for

    runs = []
    for _ in range(2):
        with make("spray_bottle", obs_mode="pointcloud") as env:
            expert = expert_for("spray_bottle")(env)
            obs, info = env.reset(seed=21)
            expert.reset()
            seq = []
            for _ in range(40):
                obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
                seq.append(np.concatenate([v.ravel().astype(np.float64) for v in obs.values()]))
                if terminated or truncated:
                    break
            runs.append(np.stack(seq))
    assert runs[0].shape == runs[1].shape
    np.testing.assert_array_equal(runs[0], runs[1])


def _task_state(env) -> tuple:
    return env.stage, env.fail_reason, env.elapsed_steps, env.seed


def test_evaluate_reads_the_state_and_leaves_the_task_as_it_was():
    from dexcraft_pb.experts import expert_for

    with make("pliers") as env:
        expert = expert_for("pliers")(env)
        obs, info = env.reset(seed=0)
        expert.reset()
        while not info["grasp"]:
            obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
            assert not (terminated or truncated)
        assert info["stage"] == env.stage == Stage.ALIGN
        # As if the grasp had not been recorded yet: the signals show the stage it moves on to, the task keeps its own.
        env.stage = int(Stage.GRASP)
        before = _task_state(env)
        first = env.evaluate()
        assert first["stage"] == Stage.ALIGN and _task_state(env) == before
        assert env.evaluate() == first and _task_state(env) == before
        # A blow-up: evaluate reports it, the step (here: its bookkeeping alone) records it, once.
        env.client.resetBaseVelocity(env.tool.body_id, [20.0, 0.0, 0.0])
        blown = env.evaluate()
        assert blown["fail"] and blown["fail_reason"] == "tool_speed"
        assert env.evaluate() == blown and _task_state(env) == before
        env._advance_stage(blown)
        assert (env.stage, env.fail_reason) == (Stage.ALIGN, "tool_speed")
        env.client.resetBaseVelocity(env.tool.body_id, [0.0, 0.0, -30.0])
        assert env.evaluate()["fail_reason"] == "tool_speed"  # the first blow-up stays the reason
