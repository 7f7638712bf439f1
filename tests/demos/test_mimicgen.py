from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.demos.retarget import pose7_to_matrix, transform_segment

from .test_dataset import _write


def _random_poses(rng, n):
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    out[:, :3, 3] = rng.normal(size=(n, 3))
    return out


def test_transform_is_identity_when_the_object_does_not_move():
    rng = np.random.default_rng(0)
    eef = _random_poses(rng, 20)
    ref = _random_poses(rng, 1)[0]
    np.testing.assert_allclose(transform_segment(eef, ref, ref), eef, atol=1e-12)


def test_a_rigid_motion_of_the_object_moves_the_path_by_exactly_that_motion():
    rng = np.random.default_rng(1)
    eef = _random_poses(rng, 30)
    ref_src = _random_poses(rng, 1)[0]
    motion = _random_poses(rng, 1)[0]
    ref_new = motion @ ref_src
    moved = transform_segment(eef, ref_src, ref_new)
    np.testing.assert_allclose(moved, motion @ eef, atol=1e-10)
    # Distances between path points and the object are preserved.
    before = np.linalg.norm(eef[:, :3, 3] - ref_src[:3, 3], axis=1)
    after = np.linalg.norm(moved[:, :3, 3] - ref_new[:3, 3], axis=1)
    np.testing.assert_allclose(before, after, atol=1e-10)


def test_pose7_round_trip():
    q = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_quat()
    m = pose7_to_matrix(np.array([0.1, 0.2, 0.3, *q]))
    np.testing.assert_allclose(m[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(Rotation.from_matrix(m[:3, :3]).as_quat(), q, atol=1e-12)


AUGMENT = """
import sys
from dexcraft_pb.demos.mimicgen import MimicGenConfig, augment
augment("lighter", sys.argv[1], 6, sys.argv[2], config=MimicGenConfig(interpolation_steps=5),
        progress=False, keep_failures=True, workers=int(sys.argv[3]))
"""


def _children(pid: int) -> list[int]:
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
            for c in (task / "children").read_text().split()]


def _running(pid: int) -> bool:
    try:  # a zombie (exited, not yet reaped by whoever inherited it) is not running
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError):
        return False


@pytest.mark.parametrize("workers", [1, 2])
def test_kill_during_augment_then_resume_gives_exactly_n(tmp_path, workers):
    sources = _write(tmp_path, n=1, steps=6, obs_mode="state")
    out = tmp_path / "aug"
    env = {**os.environ, "RL_WARNINGS": "0"}
    cmd = [sys.executable, "-c", AUGMENT, str(sources), str(out), str(workers)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:  # kill once some, but not all, trajectories exist
        if out.is_dir() and len(list(out.glob("traj_*"))) >= 2:
            break
        time.sleep(0.02)
    children = _children(proc.pid) if sys.platform.startswith("linux") else []
    assert workers == 1 or len(children) >= workers
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(list(out.glob("traj_*"))) < 6
    deadline = time.time() + 10
    while any(_running(c) for c in children) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_running(c) for c in children)  # the workers died with their parent
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    ds = DemoDataset(out)
    assert len(ds) == 6
    seeds = ds.meta["seeds"]
    assert len(set(seeds)) == 6  # none duplicated
    for td in ds:  # none truncated: every trajectory loads whole
        assert td["done"][-1] and td.batch_size[0] == td["step"][-1] + 1


def _segment(eef, tool, frame="goal"):
    from dexcraft_pb.demos.retarget import SourceSegment

    return SourceSegment(eef=eef, fingers=np.zeros((len(eef), 16)), ref=np.eye(4), tool=tool, frame=frame,
                         stages=(1, 2))


def test_in_hand_correction_moves_the_new_tool_along_the_source_tool_path():
    from dexcraft_pb.demos.retarget import in_hand_correction

    rng = np.random.default_rng(2)
    eef = _random_poses(rng, 15)
    g_src = _random_poses(rng, 1)[0]  # how the source held its tool
    segment = _segment(eef, eef @ g_src)
    tcp_now = _random_poses(rng, 1)[0]
    tool_now = tcp_now @ _random_poses(rng, 1)[0]  # the new hand holds its tool differently
    corrected = eef @ in_hand_correction(segment, tcp_now, tool_now)
    g_new = np.linalg.inv(tcp_now) @ tool_now
    np.testing.assert_allclose(corrected @ g_new, eef @ g_src, atol=1e-10)  # the tool retraces the source's


def test_lift_ends_when_the_hand_leaves_its_vertical_line():
    from dexcraft_pb.demos.retarget import lift_frames, relative_motion

    eef = np.tile(np.eye(4), (30, 1, 1))
    eef[:, 2, 3] = np.linspace(0.1, 0.3, 30)  # straight up ...
    eef[20:, 0, 3] = np.linspace(0.0, 0.2, 10)  # ... then aside from frame 21 on
    tool = eef.copy()
    tool[:5, 0, 3] += 0.03  # the tool shifting in the closing grasp does not end the lift
    segment = _segment(eef, tool)
    assert lift_frames(segment, 0.01) == 21
    here = _random_poses(np.random.default_rng(3), 1)[0]
    moved = relative_motion(eef[:21], 4, here)
    np.testing.assert_allclose(moved[4], here, atol=1e-12)
    np.testing.assert_allclose(moved[:, :3, 3] - here[:3, 3], eef[:21, :3, 3] - eef[4, :3, 3], atol=1e-12)


def test_split_source_merges_goal_relative_stages():
    from dexcraft_pb.demos.retarget import split_source

    length = 12
    stage = np.array([0] * 4 + [1] * 5 + [2] * 3)
    td = {"stage": torch.as_tensor(stage), "eef_pose": torch.as_tensor(np.tile([0, 0, 0, 0, 0, 0, 1.0], (length, 1))),
          "prev_target": torch.zeros(length, 22), "action": torch.zeros(length, 22),
          "tool_pose": torch.as_tensor(np.tile([0, 0, 0, 0, 0, 0, 1.0], (length, 1))),
          "goal_pose": torch.as_tensor(np.tile([0, 0, 1, 0, 0, 0, 1.0], (length, 1)))}
    separate = split_source(td, end_offset=2)
    assert sorted(separate) == [0, 1, 2] and len(separate[0].eef) == 6 and len(separate[1].eef) == 7
    merged = split_source(td, end_offset=2, merge_same_frame=True)
    assert sorted(merged) == [0, 1] and merged[1].stages == (1, 2) and len(merged[1].eef) == 8
    assert merged[1].frame == "goal" and merged[1].ref[2, 3] == 1.0


def test_states_match_is_bitwise():
    from dexcraft_pb.demos.dataset import Trajectory
    from dexcraft_pb.demos.mimicgen import states_match

    def traj(qpos):
        t = Trajectory(seed=0)
        t.steps = [{"qpos": np.array(q, dtype=np.float32), "action": np.zeros(22, np.float32)} for q in qpos]
        return t

    a = traj([[0.1, 0.2], [0.3, 0.4]])
    assert states_match(a, traj([[0.1, 0.2], [0.3, 0.4]]))
    assert not states_match(a, traj([[0.1, 0.2], [0.3, np.nextafter(np.float32(0.4), 1)]]))
    assert not states_match(a, traj([[0.1, 0.2]]))


def test_state_only_attempts_store_the_same_bits_as_recorded_attempts(tmp_path):
    """Attempts run without point clouds; a kept demo's stored observations come from replaying its actions —
    bit for bit what an attempt run with point clouds stores — and replaying the stored demo succeeds again."""
    from dexcraft_pb.demos.collect import collect_expert_demos, replay
    from dexcraft_pb.demos.mimicgen import MimicGenConfig, augment

    sources = tmp_path / "src"
    collect_expert_demos("spray_bottle", 1, sources, seed=0, obs_mode="pointcloud", progress=False)
    config = MimicGenConfig(interpolation_steps=10)
    out = tmp_path / "aug"
    summary = augment("spray_bottle", sources, 1, out, config=config, max_attempts=4, progress=False,
                      attempt_mode="state")
    assert summary["num_trajectories"] == 1 and summary["attempt_modes"] == {"state": summary["attempted"]}
    direct = tmp_path / "direct"
    augment("spray_bottle", sources, 1, direct, config=config, max_attempts=4, progress=False, attempt_mode="record")
    a, b = DemoDataset(out).trajectory(0), DemoDataset(direct).trajectory(0)
    assert sorted(a.keys()) == sorted(b.keys()) and a.batch_size == b.batch_size
    for key in sorted(a.keys()):  # a TensorDict iterates over its batch, not its keys
        assert torch.equal(a[key], b[key]), key
    assert summary["generation_cpu_s"] > 0 and summary["demos_per_cpu_min"] > 0
    ds = DemoDataset(out, required_keys=("pointcloud", "point_labels"))
    td = ds.trajectory(0)
    assert bool(td["success"][-1]) and td["pointcloud"].shape[1:] == (1024, 3)
    assert ds.meta["mimicgen_config"]["interpolation_steps"] == 10
    success, observations = replay(ds, 0)
    assert success and len(observations) == td.batch_size[0]
    for t in (0, len(observations) // 2, len(observations) - 1):
        np.testing.assert_array_equal(observations[t]["qpos"], td["qpos"][t].numpy())
        np.testing.assert_allclose(observations[t]["pointcloud"], td["pointcloud"][t].numpy(), atol=5e-4)
