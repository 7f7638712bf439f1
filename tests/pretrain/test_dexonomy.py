"""Dexonomy grasp files: fixture round trip, both layouts, conventions, and one clear error per bad input."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dexcraft_pb.errors import DexcraftError, UnknownNameError
from dexcraft_pb.pretrain.dexonomy import (
    GraspFileError,
    GraspFileWarning,
    iter_dexonomy_grasps,
    load_dexonomy_grasp,
    read_npy_dict,
)
from dexcraft_pb.pretrain.grasp_record import NUM_SHADOW_JOINTS, SHADOW_JOINT_LIMITS, SHADOW_JOINT_NAMES, HandQpos
from dexcraft_pb.pretrain.grasp_types import (
    GRASP_TYPES,
    UnknownGraspTypeError,
    g2d_pretrain_types,
    grasp_type,
    types_in_family,
)


def _raw(path: Path) -> dict[str, Any]:
    # The test's own independent reading of a file it wrote itself.
    return np.load(path, allow_pickle=True).item()


def _variant(tmp_path: Path, base: Path, mutate: Callable[[dict[str, Any]], None]) -> Path:
    data = _raw(base)
    mutate(data)
    out = tmp_path / "variant.npy"
    np.save(out, data, allow_pickle=True)
    return out


# --------------------------------------------------------------------------------------------- grasp types


def test_grasp_types_match_the_taxonomy_and_table_10():
    assert [gt.id for gt in GRASP_TYPES] == list(range(1, 34))
    assert len({gt.name for gt in GRASP_TYPES}) == 33
    assert all(gt.name.startswith(f"{gt.id}_") for gt in GRASP_TYPES)
    paper = g2d_pretrain_types()
    assert len(paper) == 31
    assert {gt.id for gt in GRASP_TYPES} - {gt.id for gt in paper} == {19, 21}
    assert sum(gt.g2d_pretrain_trajectories for gt in GRASP_TYPES) == 355_677  # Table 10's total
    assert grasp_type(18).name == "18_Extensior_Type"  # Dexonomy's spelling, as in its files
    fams = {f: len(types_in_family(f)) for f in ("power", "intermediate", "precision")}
    assert sum(fams.values()) == 33 and min(fams.values()) > 0


@pytest.mark.parametrize(
    "key", [1, "1_Large_Diameter", "large_diameter", "Large Diameter", "1_large_diameter"]
)
def test_grasp_type_lookup_by_id_or_name(key):
    assert grasp_type(key).id == 1


def test_grasp_type_aliases():
    assert grasp_type("18_Extension_Type").id == 18
    assert grasp_type("Distal_Type").id == 19
    assert grasp_type(31).label == "Ring"


@pytest.mark.parametrize("key", [0, 34, -1, "fingertip_large", "2_Large_Diameter", "", True, 1.0])
def test_unknown_grasp_type_is_a_clear_error(key):
    with pytest.raises(UnknownGraspTypeError) as info:
        grasp_type(key)
    assert isinstance(info.value, UnknownNameError)
    assert "grasp type" in str(info.value) or "grasp template" in str(info.value)


# --------------------------------------------------------------------------------------------- round trip


def test_fixture_round_trips_through_the_loader(dexonomy_v2):
    root, paths = dexonomy_v2
    assert len(paths) == 6
    for path in paths:
        raw = _raw(path)
        rec = load_dexonomy_grasp(path)
        assert rec.format_version == 2 and rec.hand_name == "shadow"
        assert rec.grasp_type_name == raw["tmpl_name"] and rec.grasp_type.name == raw["tmpl_name"]
        assert rec.grasp_type.in_g2d_pretrain
        for name in ("grasp", "squeeze"):
            np.testing.assert_allclose(
                getattr(rec, name).to_dexonomy_qpos(), raw[f"{name}_qpos"][0], atol=1e-6
            )
            assert getattr(rec, name).joints.shape == (NUM_SHADOW_JOINTS,)
        k = raw["pregrasp_qpos"].shape[0]
        assert rec.pregrasp.joints.shape == (k, NUM_SHADOW_JOINTS) and rec.num_pregrasp == k
        np.testing.assert_allclose(rec.pregrasp.to_dexonomy_qpos(), raw["pregrasp_qpos"], atol=1e-6)
        assert len(rec.keyframes()) == k + 2
        np.testing.assert_allclose(rec.keyframes().joints[-1], rec.squeeze.joints)
        np.testing.assert_allclose(rec.object_pos, raw["obj_pose"][:3])
        np.testing.assert_allclose(rec.object_quat_xyzw, [0.0, 0.0, 0.0, 1.0])  # wxyz identity, converted
        np.testing.assert_allclose(rec.object_scale, raw["obj_scale"])
        assert rec.object_mass == pytest.approx(0.1)
        assert rec.scene_path is not None and rec.scene_path == (root / raw["scene_path"]).resolve()
        assert rec.object_mesh_path is not None and rec.object_mesh_path.name == "simplified.obj"
        assert rec.object_mesh_path.is_file() and rec.object_name == "fixture_cylinder"
        assert trimesh.load(rec.object_mesh_path, force="mesh").is_watertight
        lo, hi = np.array(SHADOW_JOINT_LIMITS).T
        assert np.all(rec.grasp.joints >= lo - 1e-6) and np.all(rec.grasp.joints <= hi + 1e-6)


def test_records_are_read_only(dexonomy_v2):
    rec = load_dexonomy_grasp(dexonomy_v2[1][0])
    with pytest.raises(ValueError):
        rec.grasp.joints[0] = 1.0
    with pytest.raises(ValueError):
        rec.object_pos[0] = 1.0
    with pytest.raises(AttributeError):
        rec.grasp_type_id = 3  # type: ignore[misc]


def test_iter_walks_the_folder_and_skips_scene_cfgs(dexonomy_v2):
    root, paths = dexonomy_v2
    records = list(iter_dexonomy_grasps(root))  # the root also holds the scene cfg .npy
    assert [r.source_path for r in records] == paths
    assert len(list(iter_dexonomy_grasps(root / "grasp", dataset_root=root))) == len(paths)


def test_iter_reports_bad_files_and_goes_on(tmp_path, dexonomy_v2):
    base = dexonomy_v2[1][0]
    good = tmp_path / "a_good.npy"
    good.write_bytes(base.read_bytes())
    bad = tmp_path / "b_bad.npy"
    bad.write_bytes(base.read_bytes()[:100])
    errors: list[GraspFileError] = []
    records = list(iter_dexonomy_grasps(tmp_path, on_error=errors.append))
    assert len(records) == 1 and len(errors) == 1 and errors[0].path == bad
    with pytest.raises(GraspFileError):
        list(iter_dexonomy_grasps(tmp_path))
    with pytest.raises(GraspFileError, match="not a directory"):
        list(iter_dexonomy_grasps(tmp_path / "missing"))


def test_legacy_v1_layout(dexonomy_v1):
    root, paths = dexonomy_v1
    for path in paths:
        raw = _raw(path)
        assert raw["grasp_qpos"].shape == (29,) and "tmpl_name" not in raw
        rec = load_dexonomy_grasp(path)
        assert rec.format_version == 1 and rec.hand_name == "shadow"
        assert rec.grasp_type_name == raw["hand_template_name"]
        np.testing.assert_allclose(rec.grasp.to_dexonomy_qpos(), raw["grasp_qpos"], atol=1e-6)
        assert rec.pregrasp.joints.shape == (1, NUM_SHADOW_JOINTS)
        np.testing.assert_allclose(rec.object_scale, [0.08, 0.08, 0.08])  # from the inline scene cfg
        assert rec.object_mesh_path == (root / "object/fixture_cylinder/mesh/simplified.obj").resolve()


def test_unbatched_qpos_in_a_v2_file_is_accepted(tmp_path, dexonomy_v2):
    def unbatch(d: dict[str, Any]) -> None:
        d["grasp_qpos"] = d["grasp_qpos"][0]

    rec = load_dexonomy_grasp(_variant(tmp_path, dexonomy_v2[1][0], unbatch))
    assert rec.grasp.joints.shape == (NUM_SHADOW_JOINTS,)
    assert rec.scene_path is None and rec.object_mesh_path is None  # scene not found from tmp_path


# --------------------------------------------------------------------------------------------- conventions


def test_wxyz_is_converted_to_xyzw(tmp_path, dexonomy_v2):
    half = math.sqrt(0.5)  # 90 degrees about z: w = cos 45, z = sin 45

    def rotate(d: dict[str, Any]) -> None:
        d["grasp_qpos"][0, 3:7] = [half, 0.0, 0.0, half]
        d["obj_pose"] = np.array([0.1, 0.2, 0.3, half, half, 0.0, 0.0])  # 90 degrees about x

    rec = load_dexonomy_grasp(_variant(tmp_path, dexonomy_v2[1][0], rotate))
    np.testing.assert_allclose(rec.grasp.root_quat_xyzw, [0.0, 0.0, half, half], atol=1e-7)
    np.testing.assert_allclose(
        Rotation.from_quat(rec.grasp.root_quat_xyzw).apply([1, 0, 0]), [0, 1, 0], atol=1e-6
    )
    np.testing.assert_allclose(rec.grasp.root_matrix()[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(rec.object_quat_xyzw, [half, 0.0, 0.0, half], atol=1e-7)
    np.testing.assert_allclose(
        Rotation.from_quat(rec.object_quat_xyzw).apply([0, 1, 0]), [0, 0, 1], atol=1e-6
    )
    np.testing.assert_allclose(rec.object_pos, [0.1, 0.2, 0.3])


def test_hand_qpos_round_trip_and_names():
    assert len(SHADOW_JOINT_NAMES) == NUM_SHADOW_JOINTS == len(SHADOW_JOINT_LIMITS)
    assert SHADOW_JOINT_NAMES[:4] == ("FFJ4", "FFJ3", "FFJ2", "FFJ1") and SHADOW_JOINT_NAMES[12] == "LFJ5"
    qpos = np.concatenate([[0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0], np.linspace(0, 1, 22)])
    hand = HandQpos.from_dexonomy_qpos(qpos)
    np.testing.assert_allclose(hand.root_quat_xyzw, [0, 0, 0, 1])
    np.testing.assert_allclose(hand.to_dexonomy_qpos(), qpos)
    with pytest.raises(ValueError):
        HandQpos(np.zeros(3), np.zeros(4), np.zeros(21))


def test_quaternion_norm_tolerances(tmp_path, dexonomy_v2):
    base = dexonomy_v2[1][0]

    def scaled(factor: float) -> Callable[[dict[str, Any]], None]:
        def mutate(d: dict[str, Any]) -> None:
            d["grasp_qpos"] = d["grasp_qpos"].astype(np.float64)
            d["grasp_qpos"][0, 3:7] *= factor

        return mutate

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = load_dexonomy_grasp(_variant(tmp_path, base, scaled(1.0005)))  # round-off: silent
    assert np.linalg.norm(rec.grasp.root_quat_xyzw) == pytest.approx(1.0, abs=1e-12)
    with pytest.warns(GraspFileWarning, match="normalised"):
        rec = load_dexonomy_grasp(_variant(tmp_path, base, scaled(1.005)))
    assert np.linalg.norm(rec.grasp.root_quat_xyzw) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(GraspFileError, match="quaternion of norm"):
        load_dexonomy_grasp(_variant(tmp_path, base, scaled(1.05)))


# --------------------------------------------------------------------------------------------- bad inputs


def _set(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(d: dict[str, Any]) -> None:
        d[key] = value(d) if callable(value) else value

    return mutate


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda d: d.pop(key)


def _poke(key: str, index: tuple[int, ...], value: float) -> Callable[[dict[str, Any]], None]:
    def mutate(d: dict[str, Any]) -> None:
        d[key] = np.array(d[key], dtype=np.float64)
        d[key][index] = value

    return mutate


MALFORMED = {
    "grasp_qpos_28_wide": (
        _set("grasp_qpos", lambda d: d["grasp_qpos"][:, :28]),
        r"'grasp_qpos' has shape \(1, 28\)",
    ),
    "two_grasps": (
        _set("grasp_qpos", lambda d: np.repeat(d["grasp_qpos"], 2, 0)),
        r"'grasp_qpos' has shape \(2, 29\)",
    ),
    "pregrasp_3d": (_set("pregrasp_qpos", lambda d: d["pregrasp_qpos"][None]), r"'pregrasp_qpos' has shape"),
    "missing_squeeze": (_drop("squeeze_qpos"), r"missing key 'squeeze_qpos'"),
    "missing_template": (_drop("tmpl_name"), r"missing key 'tmpl_name'"),
    "missing_obj_pose": (_drop("obj_pose"), r"missing key 'obj_pose'"),
    "bad_quaternion": (_poke("grasp_qpos", (0, 3), 3.0), r"'grasp_qpos' has a quaternion of norm"),
    "zero_quaternion": (_set("obj_pose", np.zeros(7)), r"'obj_pose' has a quaternion of norm 0"),
    "nan_joint": (_poke("grasp_qpos", (0, 12), np.nan), r"'grasp_qpos' contains non-finite"),
    "inf_pregrasp": (_poke("pregrasp_qpos", (0, 0), np.inf), r"'pregrasp_qpos' contains non-finite"),
    "unknown_template": (
        _set("tmpl_name", "fingertip_large"),
        r"unknown grasp template name 'fingertip_large'",
    ),
    "template_not_str": (_set("tmpl_name", 7), r"'tmpl_name' must be a string"),
    "qpos_as_strings": (
        _set("grasp_qpos", np.array([["0.1"] * 29])),
        r"'grasp_qpos' must be a numeric array",
    ),
    "leap_hand": (_set("hand_name", "leap"), r"hand 'leap' is not the Shadow hand"),
    "obj_scale_shape": (_set("obj_scale", np.ones(2)), r"'obj_scale' must be three positive numbers"),
    "obj_pose_shape": (_set("obj_pose", np.zeros(6)), r"'obj_pose' has shape \(6,\)"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_grasp_raises_one_clear_error(tmp_path, dexonomy_v2, case):
    mutate, pattern = MALFORMED[case]
    path = _variant(tmp_path, dexonomy_v2[1][0], mutate)
    with pytest.raises(GraspFileError, match=pattern) as info:
        load_dexonomy_grasp(path)
    assert str(path) in str(info.value) and info.value.path == path
    assert isinstance(info.value, DexcraftError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("cut", [0, 10, 60, 200, -20])
def test_truncated_file(tmp_path, dexonomy_v2, cut):
    data = dexonomy_v2[1][0].read_bytes()
    path = tmp_path / "cut.npy"
    path.write_bytes(data[:cut])
    with pytest.raises(GraspFileError, match="truncated or corrupt") as info:
        load_dexonomy_grasp(path)
    assert str(path) in str(info.value)


def test_corrupt_and_foreign_files(tmp_path):
    junk = tmp_path / "junk.npy"
    junk.write_bytes(b"this is not a numpy file at all" * 10)
    with pytest.raises(GraspFileError, match="truncated or corrupt"):
        load_dexonomy_grasp(junk)
    plain = tmp_path / "plain.npy"
    np.save(plain, np.zeros((3, 29)))
    with pytest.raises(GraspFileError, match="not a Dexonomy dict file"):
        load_dexonomy_grasp(plain)
    listed = tmp_path / "list.npy"
    np.save(listed, np.array([1, "a"], dtype=object), allow_pickle=True)
    with pytest.raises(GraspFileError, match="not a Dexonomy dict file"):
        load_dexonomy_grasp(listed)
    with pytest.raises(GraspFileError, match="file not found"):
        load_dexonomy_grasp(tmp_path / "absent.npy")


class _Exploit:
    """Unpickling this would create a file: the reader must refuse before anything runs."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.touch, (self.marker,))


def test_reader_refuses_code_in_pickles(tmp_path):
    marker = tmp_path / "pwned"
    payload = np.empty((), dtype=object)
    payload[()] = {"tmpl_name": "1_Large_Diameter", "grasp_qpos": _Exploit(marker)}
    path = tmp_path / "evil.npy"
    np.save(path, payload, allow_pickle=True)
    with pytest.raises(GraspFileError, match="refusing to unpickle"):
        read_npy_dict(path)
    assert not marker.exists()


def test_scene_cfg_problems_name_the_scene_file(tmp_path, dexonomy_v2):
    paths = dexonomy_v2[1]
    scene = tmp_path / "scene.npy"
    np.save(scene, {"scene": {}, "task": {"obj_name": "ghost"}}, allow_pickle=True)
    path = _variant(tmp_path, paths[0], _set("scene_path", str(scene)))
    with pytest.raises(GraspFileError, match="no object 'ghost'") as info:
        load_dexonomy_grasp(path)
    assert info.value.path == scene
