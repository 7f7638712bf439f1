"""The GraspXL converter on a synthetic fixture in GraspXL's documented layout: shards that ``pretrain-data
stats`` reads and ``dexcraft pretrain`` trains on, Allegro joints in their Shadow slots, bad files refused."""

from __future__ import annotations

import json
import math
import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.graspxl import (
    ALLEGRO_LOWER,
    ALLEGRO_UPPER,
    HAND_KEY,
    STRIDE,
    TABLE_TOP_Z,
    VIRTUAL_JOINTS,
    allegro_to_shadow_slots,
)
from dexcraft_pb.pretrain.reader import PretrainDataset
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER
from learning.cli.main import main


def write_graspxl_fixture(root: Path, object_ids: Sequence[str] = ("0a1b2c3d", "4e5f6a7b"),
                          per_object: int = 1, frames: int = 160, seed: int = 0) -> tuple[Path, Path]:
    """A small synthetic dataset in GraspXL's documented layout (tests): (trajectory folder, object folder).

    Boxes of 6-9 cm on a table at z = 0.5 m, object at (1.0, 0, ~0.55); the wrist comes in from above for 80
    frames with the fingers closing, holds 30, then hand and object lift 0.3 m together over 50.
    """
    import trimesh

    rng = np.random.default_rng(seed)
    root = Path(root)
    traj_root, obj_root = root / "allegro_dataset_1" / "large", root / "object_dataset" / "large"
    for oid in object_ids:
        size = rng.uniform(0.06, 0.09, 3)
        (obj_root / oid).mkdir(parents=True, exist_ok=True)
        trimesh.creation.box(extents=size).export(obj_root / oid / f"{oid}.obj")
        for n in range(per_object):
            grasp, hold = int(0.5 * frames), int(0.6875 * frames)
            lift = np.clip((np.arange(frames) - hold) / max(frames - hold, 1), 0.0, 1.0) * 0.3
            obj_trans = np.stack([np.full(frames, 1.0), np.zeros(frames), 0.5 + size[2] / 2 + lift], 1)
            yaw = rng.uniform(-math.pi, math.pi)
            # palm down (Allegro palm normal +x turned to -z), fingers along the world x axis
            hand0 = Rotation.from_euler("y", 90.0, degrees=True) * Rotation.from_euler("x", yaw)
            approach = np.clip(1.0 - np.arange(frames) / grasp, 0.0, 1.0)
            hand_trans = obj_trans + np.array([-0.05, 0.0, size[2] / 2 + 0.03]) + approach[:, None] * [0, 0, 0.15]
            close = np.clip(np.arange(frames) / grasp, 0.0, 1.0)[:, None]
            joints = ALLEGRO_LOWER.clip(0.0) + close * (0.6 * ALLEGRO_UPPER)
            joints[:, 12] = 1.539  # as every released file starts (beyond the URDF limit)
            pose = np.concatenate([np.zeros((frames, VIRTUAL_JOINTS)), joints], 1)
            data = {f"{HAND_KEY}/trans": hand_trans, f"{HAND_KEY}/rot": np.tile(hand0.as_rotvec(), (frames, 1)),
                    f"{HAND_KEY}/pose": pose, f"{oid}/trans": obj_trans, f"{oid}/rot": np.zeros((frames, 3)),
                    f"{oid}/angle": np.zeros((frames, 1))}
            (traj_root / oid).mkdir(parents=True, exist_ok=True)
            np.save(traj_root / oid / f"allegro_{n}.npy", {k: v.astype(np.float32) for k, v in data.items()},
                    allow_pickle=True)
    return traj_root, obj_root


@pytest.fixture(scope="module")
def graspxl(tmp_path_factory) -> tuple[Path, Path]:
    return write_graspxl_fixture(tmp_path_factory.mktemp("graspxl"), per_object=1)


@pytest.fixture(scope="module")
def converted(graspxl, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("conv") / "g2d_graspxl"
    traj, objects = graspxl
    assert main(["pretrain-data", "convert-graspxl", str(traj), "--objects", str(objects), "--out", str(out),
                 "--json"]) == 0
    return out


def test_allegro_joints_go_to_the_shadow_slots_of_leap_joints():
    slots = allegro_to_shadow_slots()
    names = [SHADOW_JOINT_ORDER[s] for s in slots]
    assert names[:4] == ["FFJ4", "FFJ3", "FFJ2", "FFJ1"] and names[8:12] == ["RFJ4", "RFJ3", "RFJ2", "RFJ1"]
    assert names[12:] == ["THJ4", "THJ5", "THJ2", "THJ1"] and len(set(slots)) == 16


def test_converted_folder_reads_as_g2d_pretrain(converted, graspxl, capsys):
    meta = json.loads((converted / "pretrain.json").read_text())
    assert meta["generation"]["source"] == "graspxl" and meta["num_trajectories"] == 2
    data = PretrainDataset(converted, pointcloud=False)
    td = data.stored(0)
    n = 160 // STRIDE
    assert td["action"].shape == (n, 28) and td["qpos"].shape == (n, 28) and td["hand_kp"].shape == (n, 16, 3)
    stages = td["stage"].tolist()
    assert stages[0] == PretrainStage.APPROACH and stages[-1] == PretrainStage.LIFT and stages == sorted(stages)
    # the table top of the file (z = 0.5) is moved to TABLE_TOP_Z; the object rises with the lift
    tool = td["tool_pose"].numpy()
    assert tool[-1, 2] - tool[0, 2] == pytest.approx(0.3 * (155 - 110) / 50, abs=1e-4)  # last kept frame: 155
    assert TABLE_TOP_Z < tool[0, 2] < TABLE_TOP_Z + 0.06
    # actions integrate to the stored palm and joint states (no step is clipped on this fixture)
    qpos = td["qpos"].numpy()
    np.testing.assert_allclose(qpos[0, :3] + td["action"].numpy()[:-1, :3].sum(0), qpos[-1, :3], atol=1e-4)
    np.testing.assert_allclose(qpos[0, 6:] + td["action"].numpy()[:-1, 6:].sum(0), qpos[-1, 6:], atol=1e-4)
    # Allegro joint_1.0 (index MCP) lands on FFJ3; the little finger stays open
    lf = [SHADOW_JOINT_ORDER.index(j) for j in ("LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1")]
    assert np.all(qpos[:, 6:][:, lf] == 0.0)
    assert qpos[-1, 6 + SHADOW_JOINT_ORDER.index("FFJ3")] == pytest.approx(0.6 * ALLEGRO_UPPER[1], abs=1e-3)
    clouds = PretrainDataset(converted).trajectory(0, slice(0, 2))
    assert clouds["pointcloud"].shape[0] == 2 and (clouds["point_labels"][..., 0] > 0).any()  # the object
    capsys.readouterr()
    assert main(["pretrain-data", "stats", str(converted), "--no-figures", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert stats["num_trajectories"] == 2 and stats["source"] == "graspxl"


def test_pretrain_trains_on_the_converted_folder(converted, tmp_path, capsys):
    out = tmp_path / "pt"
    assert main(["pretrain", "--data", str(converted), "--config", "laptop", "--out", str(out), "--steps", "5",
                 "--batch-size", "4", "--threads", "1", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 5 and np.isfinite(summary["final_loss"])


def test_a_rerun_resumes_and_adds_nothing(converted, graspxl, capsys):
    before = (converted / "attempts.jsonl").read_bytes()
    traj, objects = graspxl
    assert main(["pretrain-data", "convert-graspxl", str(traj), "--objects", str(objects), "--out", str(converted),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip())["converted"] == 0
    assert (converted / "attempts.jsonl").read_bytes() == before


def _write(path: Path, data: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, data, allow_pickle=True)
    return path


class _Evil:
    def __reduce__(self):
        return (print, ("unpickled",))


@pytest.mark.parametrize("case", ["mano", "leap", "missing", "extra", "pickle"])
def test_undocumented_files_are_refused_with_one_line(graspxl, tmp_path, capsys, case):
    traj, objects = graspxl
    good = next(traj.rglob("*.npy"))
    data = dict(np.load(good, allow_pickle=True).item())  # our own fixture file: safe to load plainly
    name = "allegro_0.npy"
    if case == "mano":
        data[f"{HAND_KEY}/pose"] = np.zeros((160, 48), dtype=np.float32)
    elif case == "leap":
        name = "leap_0.npy"
    elif case == "missing":
        del data[f"{HAND_KEY}/rot"]
    elif case == "extra":
        data["left_hand/trans"] = np.zeros((160, 3), dtype=np.float32)
    src = tmp_path / "src" / name
    if case == "pickle":
        src.parent.mkdir(parents=True)
        with src.open("wb") as handle:
            np.lib.format.write_array_header_1_0(handle, {"descr": "|O", "fortran_order": False, "shape": ()})
            pickle.dump(_Evil(), handle)
    else:
        _write(src, data)
    out = tmp_path / "out"
    assert main(["pretrain-data", "convert-graspxl", str(src.parent), "--objects", str(objects), "--out",
                 str(out)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.count("\n") == 0 and str(src) in err and "unpickled" not in captured.out
    expected = {"mano": "only the Allegro layout", "leap": "joint order is not documented", "missing":
                "missing right_hand/rot", "extra": "left_hand", "pickle": "refusing to unpickle"}[case]
    assert expected in err and not out.exists()
