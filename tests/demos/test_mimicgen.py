from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.demos.mimicgen import pose7_to_matrix, transform_segment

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
        progress=False, keep_failures=True)
"""


def test_kill_during_augment_then_resume_gives_exactly_n(tmp_path):
    sources = _write(tmp_path, n=1, steps=6, obs_mode="state")
    out = tmp_path / "aug"
    env = {**os.environ, "RL_WARNINGS": "0"}
    proc = subprocess.Popen([sys.executable, "-c", AUGMENT, str(sources), str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:  # kill once some, but not all, trajectories exist
        if out.is_dir() and len(list(out.glob("traj_*"))) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(list(out.glob("traj_*"))) < 6
    subprocess.run([sys.executable, "-c", AUGMENT, str(sources), str(out)], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)
    ds = DemoDataset(out)
    assert len(ds) == 6
    seeds = ds.meta["seeds"]
    assert len(set(seeds)) == 6  # none duplicated
    for td in ds:  # none truncated: every trajectory loads whole
        assert td["done"][-1] and td.batch_size[0] == td["step"][-1] + 1
