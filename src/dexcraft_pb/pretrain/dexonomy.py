"""Dexonomy grasp files (``.npy`` dicts, layouts v1 and v2), read into the project's :class:`GraspRecord`.

A Dexonomy grasp is one ``.npy`` file holding a pickled Python dict (reference/robot_assets.md §3.3). Its
hand poses are 29 numbers: the hand root position (metres, world), the root quaternion **w first** (MuJoCo),
then the 22 Shadow joints in ``SHADOW_JOINT_NAMES`` order. The hand root is Dexonomy's freejoint body,
0.034 m below ``rh_palm``. Two layouts exist:

- v2 (current API): ``tmpl_name``, ``hand_name``, ``scene_path`` (a scene-cfg ``.npy``), ``obj_pose`` (7,)
  xyz + quaternion wxyz, ``obj_scale`` (3,), ``grasp_qpos`` / ``squeeze_qpos`` (1, 29), ``pregrasp_qpos``
  (K, 29).
- v1 (legacy dataset): ``hand_template_name``, ``hand_type``, an inline ``scene_cfg`` dict naming its object
  by ``interest_obj_name``, and unbatched (29,) qpos arrays.

:func:`load_dexonomy_grasp` turns either into a ``GraspRecord``: quaternions xyzw
(``dexcraft_pb.sim.pose``), plain float64 arrays, read-only. Every problem with a file raises one
:class:`GraspFileError` that names the file and the problem. Keys other than the documented ones are never
read.

The pregrasp rows are ordered as Dexonomy stores them: from the farthest, most open pose (row 0) toward the
grasp (row K-1); a trajectory visits pregrasp[0..K-1], then grasp, then squeeze. Small datasets in this
format for tests come from :mod:`~dexcraft_pb.pretrain.dexonomy_fixture`.
"""

from __future__ import annotations

import os
import pickle
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.pretrain.grasp_record import DEFAULT_OBJECT_MASS, NUM_SHADOW_JOINTS, GraspRecord, HandQpos
from dexcraft_pb.pretrain.grasp_types import UnknownGraspTypeError, grasp_type
from dexcraft_pb.sim.pose import quat_wxyz_to_xyzw

QPOS_WIDTH = 7 + NUM_SHADOW_JOINTS
QUAT_NORMALIZE_TOL = 1e-3  # |norm - 1| up to this: float32 round-off, normalised silently
QUAT_REJECT_TOL = 1e-2  # beyond this the file is wrong; in between it is normalised with a warning


class GraspFileError(DexcraftError, ValueError):
    """A grasp or scene-cfg file that cannot be used; the message names the file and the problem."""

    def __init__(self, path: str | os.PathLike[str], problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class GraspFileWarning(UserWarning):
    """Something in a grasp file was repaired (e.g. a quaternion normalised) rather than rejected."""


# --------------------------------------------------------------------------------------------- reading files


# What numpy writes when it pickles a dict of arrays, numpy scalars and Python containers; a Dexonomy file
# needs nothing else, so nothing else may be constructed while unpickling (numpy 1.x files say numpy.core).
_ALLOWED_PICKLE_GLOBALS: frozenset[tuple[str, str]] = frozenset(
    {(m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")}
    | {("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode")}
    | {("builtins", n) for n in ("set", "frozenset", "complex", "slice")}
    | {("collections", "OrderedDict")}
)


class _DisallowedGlobal(pickle.UnpicklingError):
    pass


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED_PICKLE_GLOBALS:
            raise _DisallowedGlobal(f"{module}.{name}")
        if module.startswith("numpy.core"):  # numpy 1.x module path in older files; numpy 2 renamed it
            module = "numpy._core" + module[len("numpy.core") :]
        return super().find_class(module, name)


def read_npy_dict(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The dict stored in a Dexonomy-style ``.npy`` file (a grasp or a scene cfg).

    Why pickle at all: Dexonomy saves each grasp with ``np.save(path, dict)``, which numpy can only store as a
    pickled 0-d object array, so ``np.load(path, allow_pickle=True)`` would be the plain way to read it.
    Unpickling can run arbitrary code from a downloaded file, so this is the only place in the project that
    unpickles, and it does so with an unpickler that may construct nothing but numpy arrays, dtypes, numpy
    scalars and plain containers. Anything else is refused with a :class:`GraspFileError`.
    """
    path = Path(path)
    try:
        with path.open("rb") as handle:
            version = np.lib.format.read_magic(handle)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
            elif version == (2, 0):
                shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
            else:
                raise GraspFileError(path, f"unsupported .npy format version {version}")
            if dtype != np.dtype(object) or shape != ():
                raise GraspFileError(
                    path, f"not a Dexonomy dict file: it holds a {dtype} array of shape {shape}, not a dict"
                )
            payload = _NumpyOnlyUnpickler(handle).load()
    except GraspFileError:
        raise
    except FileNotFoundError:
        raise GraspFileError(path, "file not found") from None
    except _DisallowedGlobal as exc:
        raise GraspFileError(
            path,
            f"refusing to unpickle {exc}: a Dexonomy file holds only arrays, numbers, strings and containers",
        ) from None
    except Exception as exc:  # numpy and pickle raise many types for a cut-off or damaged file
        raise GraspFileError(path, f"truncated or corrupt .npy file ({type(exc).__name__}: {exc})") from None
    value = payload.item() if isinstance(payload, np.ndarray) and payload.shape == () else payload
    if not isinstance(value, dict):
        raise GraspFileError(path, f"not a Dexonomy dict file: it holds a {type(value).__name__}")
    return value



def _require(data: Mapping[str, Any], key: str, path: Path) -> Any:
    if key not in data:
        raise GraspFileError(path, f"missing key '{key}'")
    return data[key]


def _as_str(value: Any, key: str, path: Path) -> str:
    if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "US":
        value = value.item()
    if isinstance(value, bytes):
        value = value.decode("utf-8", errors="replace")
    if not isinstance(value, str):
        raise GraspFileError(path, f"'{key}' must be a string, got {type(value).__name__}")
    return value


def _as_float_array(value: Any, key: str, path: Path) -> np.ndarray:
    if isinstance(value, str | bytes):
        raise GraspFileError(path, f"'{key}' must be a numeric array, got a string")
    try:
        array = np.asarray(value)
    except Exception:  # ragged nested lists and the like
        raise GraspFileError(path, f"'{key}' must be a numeric array") from None
    if array.dtype.kind not in "fiu":
        raise GraspFileError(path, f"'{key}' must be a numeric array, got dtype {array.dtype}")
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        raise GraspFileError(path, f"'{key}' contains non-finite values (NaN or inf)")
    return array


def _qpos_rows(value: Any, key: str, path: Path, *, single: bool) -> np.ndarray:
    """(n, 29) rows from a (29,) or (n, 29) array; ``single`` demands n == 1."""
    array = _as_float_array(value, key, path)
    what = f"{QPOS_WIDTH} = xyz + wxyz quaternion + {NUM_SHADOW_JOINTS} Shadow joints"
    if array.ndim == 1:
        array = array[None]
    if array.ndim != 2 or array.shape[1] != QPOS_WIDTH or (single and array.shape[0] != 1):
        expected = (
            f"({QPOS_WIDTH},) or (1, {QPOS_WIDTH})" if single else f"({QPOS_WIDTH},) or (K, {QPOS_WIDTH})"
        )
        raise GraspFileError(path, f"'{key}' has shape {np.shape(value)}; expected {expected} ({what})")
    if array.shape[0] == 0:
        raise GraspFileError(path, f"'{key}' has no rows")
    return array


def _unit_quats_xyzw(q_wxyz: np.ndarray, key: str, path: Path) -> np.ndarray:
    """Normalised xyzw quaternions from (n, 4) wxyz ones, rejecting any whose norm is far from 1."""
    norms = np.linalg.norm(q_wxyz, axis=-1)
    deviation = np.abs(norms - 1.0)
    worst = int(np.argmax(deviation))
    if deviation[worst] > QUAT_REJECT_TOL:
        raise GraspFileError(
            path,
            f"'{key}' has a quaternion of norm {norms[worst]:.6g} (row {worst}); a rotation needs norm 1 "
            f"(tolerance {QUAT_REJECT_TOL:g})",
        )
    if deviation[worst] > QUAT_NORMALIZE_TOL:
        warnings.warn(
            f"{path}: '{key}' quaternion norm {norms[worst]:.6g} normalised", GraspFileWarning, stacklevel=4
        )
    return quat_wxyz_to_xyzw(q_wxyz / norms[:, None])


def _hand_qpos(value: Any, key: str, path: Path, *, single: bool) -> HandQpos:
    rows = _qpos_rows(value, key, path, single=single)
    quat = _unit_quats_xyzw(rows[:, 3:7], key, path)
    hand = HandQpos(rows[:, :3], quat, rows[:, 7:])
    return hand[0] if single else hand


# --------------------------------------------------------------------------------------------- scene configs


def _find_relative(ref: str, bases: list[Path]) -> Path | None:
    """``ref`` itself when absolute, else the first ``base / ref`` that exists."""
    candidate = Path(ref)
    if candidate.is_absolute():
        return candidate if candidate.exists() else None
    for base in bases:
        if (base / candidate).exists():
            return (base / candidate).resolve()
    return None


def _search_bases(path: Path, dataset_root: Path | None) -> list[Path]:
    # Dexonomy stores paths relative to its dataset root, which sits some levels above each grasp file.
    here = path.resolve().parent
    return ([dataset_root] if dataset_root is not None else []) + [here, *here.parents]


@dataclass(frozen=True)
class _SceneObject:
    name: str | None = None
    mesh_path: Path | None = None
    mass: float = DEFAULT_OBJECT_MASS
    pose_wxyz: np.ndarray | None = None
    scale: np.ndarray | None = None


def _scene_object(cfg: Any, cfg_path: Path, mesh_bases: list[Path]) -> _SceneObject:
    """The object of interest in a scene cfg (v2 ``task.obj_name`` or v1 ``interest_obj_name``)."""
    if not isinstance(cfg, dict) or not isinstance(cfg.get("scene"), dict):
        raise GraspFileError(cfg_path, "scene cfg has no 'scene' dict")
    task = cfg.get("task")
    if isinstance(task, dict) and "obj_name" in task:
        name = _as_str(task["obj_name"], "task.obj_name", cfg_path)
    elif "interest_obj_name" in cfg:
        name = _as_str(cfg["interest_obj_name"], "interest_obj_name", cfg_path)
    else:
        raise GraspFileError(cfg_path, "scene cfg names no object (missing 'task.obj_name')")
    entry = cfg["scene"].get(name)
    if not isinstance(entry, dict):
        raise GraspFileError(cfg_path, f"scene cfg has no object '{name}' in 'scene'")
    if entry.get("type") == "articulated_object" and isinstance(task, dict) and "part_name" in task:
        part = _as_str(task["part_name"], "task.part_name", cfg_path)
        part_info = entry.get("part_info")
        if not isinstance(part_info, dict) or not isinstance(part_info.get(part), dict):
            raise GraspFileError(cfg_path, f"scene cfg has no part '{part}' for '{name}'")
        mesh_entry = part_info[part]
    else:
        mesh_entry = entry
    mesh_path = None
    if "file_path" in mesh_entry:
        mesh_path = _find_relative(_as_str(mesh_entry["file_path"], "file_path", cfg_path), mesh_bases)
    mass = DEFAULT_OBJECT_MASS
    if "mass" in entry:
        mass_array = _as_float_array(entry["mass"], "mass", cfg_path)
        if mass_array.size != 1 or mass_array.item() <= 0:
            raise GraspFileError(
                cfg_path, f"object mass must be a positive number, got {mass_array.tolist()}"
            )
        mass = float(mass_array.item())
    pose = _as_float_array(entry["pose"], "pose", cfg_path) if "pose" in entry else None
    scale = _as_float_array(entry["scale"], "scale", cfg_path) if "scale" in entry else None
    return _SceneObject(name, mesh_path, mass, pose, scale)


# --------------------------------------------------------------------------------------------- loading


def _looks_like_scene_cfg(data: Mapping[str, Any]) -> bool:
    return "scene" in data and "grasp_qpos" not in data


def _parse_grasp(data: dict[str, Any], path: Path, dataset_root: Path | None) -> GraspRecord:
    if "tmpl_name" in data:
        version, tmpl_key, hand_key = 2, "tmpl_name", "hand_name"
    elif "hand_template_name" in data:
        version, tmpl_key, hand_key = 1, "hand_template_name", "hand_type"
    else:
        raise GraspFileError(path, "missing key 'tmpl_name' (or the legacy 'hand_template_name')")

    hand_name = _as_str(data[hand_key], hand_key, path) if hand_key in data else None
    if hand_name is not None and "shadow" not in hand_name.lower():
        raise GraspFileError(path, f"hand '{hand_name}' is not the Shadow hand")
    template = _as_str(data[tmpl_key], tmpl_key, path)
    try:
        gtype = grasp_type(template)
    except UnknownGraspTypeError as exc:
        raise GraspFileError(path, str(exc)) from None

    grasp = _hand_qpos(_require(data, "grasp_qpos", path), "grasp_qpos", path, single=True)
    squeeze = _hand_qpos(_require(data, "squeeze_qpos", path), "squeeze_qpos", path, single=True)
    pregrasp = _hand_qpos(_require(data, "pregrasp_qpos", path), "pregrasp_qpos", path, single=False)

    bases = _search_bases(path, dataset_root)
    scene = _SceneObject()
    scene_path = None
    if version == 2 and "scene_path" in data:
        scene_path = _find_relative(_as_str(data["scene_path"], "scene_path", path), bases)
        if scene_path is not None:
            scene = _scene_object(read_npy_dict(scene_path), scene_path, [scene_path.parent, *bases])
    elif version == 1:
        scene = _scene_object(_require(data, "scene_cfg", path), path, bases)

    if "obj_pose" in data:
        pose = _as_float_array(data["obj_pose"], "obj_pose", path)
    elif scene.pose_wxyz is not None:
        pose = scene.pose_wxyz
    else:
        raise GraspFileError(path, "missing key 'obj_pose'")
    if pose.shape != (7,):
        raise GraspFileError(
            path, f"'obj_pose' has shape {pose.shape}; expected (7,) = xyz + wxyz quaternion"
        )
    if "obj_scale" in data:
        scale = _as_float_array(data["obj_scale"], "obj_scale", path)
    elif scene.scale is not None:
        scale = scene.scale
    else:
        raise GraspFileError(path, "missing key 'obj_scale'")
    if scale.shape != (3,) or np.any(scale <= 0):
        raise GraspFileError(path, f"'obj_scale' must be three positive numbers, got {scale.tolist()}")

    return GraspRecord(
        source_path=path,
        format_version=version,
        hand_name=hand_name,
        grasp_type_id=gtype.id,
        grasp_type_name=gtype.name,
        pregrasp=pregrasp,
        grasp=grasp,
        squeeze=squeeze,
        object_pos=pose[:3],
        object_quat_xyzw=_unit_quats_xyzw(pose[None, 3:7], "obj_pose", path)[0],
        object_scale=scale,
        object_mass=scene.mass,
        object_name=scene.name,
        scene_path=scene_path,
        object_mesh_path=scene.mesh_path,
    )


def load_dexonomy_grasp(
    path: str | os.PathLike[str], dataset_root: str | os.PathLike[str] | None = None
) -> GraspRecord:
    """Read one Dexonomy grasp file (v2 or legacy v1).

    Args:
        path: the grasp ``.npy``.
        dataset_root: where the file's relative ``scene_path`` starts; when None, the grasp file's own folder
            and each folder above it are tried in turn.

    Raises:
        GraspFileError: missing key, wrong shape, non-finite value, bad quaternion, unknown template, a file
            that is not a Dexonomy dict, or a truncated/corrupt file.
    """
    path = Path(path)
    root = Path(dataset_root) if dataset_root is not None else None
    return _parse_grasp(read_npy_dict(path), path, root)


def iter_dexonomy_grasps(
    root_dir: str | os.PathLike[str],
    *,
    dataset_root: str | os.PathLike[str] | None = None,
    on_error: Callable[[GraspFileError], None] | None = None,
) -> Iterator[GraspRecord]:
    """Every grasp under ``root_dir`` (recursive, sorted by path); scene-cfg ``.npy`` files are skipped.

    Args:
        on_error: when given, a bad file is passed to it and the walk goes on; when None the error is raised.
    """
    root_dir = Path(root_dir)
    if not root_dir.is_dir():
        raise GraspFileError(root_dir, "not a directory")
    root = Path(dataset_root) if dataset_root is not None else None
    for path in sorted(root_dir.rglob("*.npy")):
        try:
            data = read_npy_dict(path)
            if _looks_like_scene_cfg(data):
                continue
            record = _parse_grasp(data, path, root)
        except GraspFileError as exc:
            if on_error is None:
                raise
            on_error(exc)
            continue
        yield record


