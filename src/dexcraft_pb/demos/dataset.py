"""Demonstration datasets: a folder of complete trajectories (memmap TensorDicts) plus ``meta.json``.

Layout::

    DIR/meta.json           format, version, task, hand, source, obs mode, keys, counts, seeds
    DIR/traj_000000/        one trajectory: a memmapped TensorDict with batch size [T]
    DIR/traj_000001/ ...

Crash safety: a trajectory is written under a temporary name and renamed into place only when complete, and
``meta.json`` is rewritten (atomically) from the folders after each one; so a killed writer leaves either a
whole trajectory or nothing, and a rerun resumes from the folders, losing and duplicating nothing.

Storage: point clouds are stored as float16 (±0.25 mm at 0.5 m, far below the ~5 mm camera error) and point
labels as uint8, which halves the size on disk; the reader returns float32. Every trajectory carries
``episode`` (its id) and ``step`` (index) so torchrl's ``SliceSampler`` draws windows inside one trajectory.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from dexcraft_pb.demos.subgoals import DEFAULT_SUBGOAL_RULE, SUBGOAL_RULES, subgoal_labels
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import FolderLock, OutputError, output_error, write_atomic, write_new_file
from dexcraft_pb.keys import (
    ACTION,
    GOAL_HAND_KP,
    N_KEYPOINTS,
    N_STAGES,
    OBS_MODES,
    SIGNAL_KEYS,
    STAGE,
    observation_keys,
)
from dexcraft_pb.robots.controllers import real_array
from dexcraft_pb.robots.joint_orders import LEAP_ACTION_DIM, SHADOW_ACTION_DIM

FORMAT = "dexcraft-demos"
VERSION = 1
TRAJ_PREFIX = "traj_"
TMP_PREFIX = ".tmp-"

# Keys every trajectory has, besides the observation keys of its obs mode.
STEP_KEYS = ("action", "stage", *SIGNAL_KEYS, "tool_pose", "goal_pose", "joint_position", "goal_hand_kp", "episode",
             "step", "done")
STORED_DTYPES = {"pointcloud": torch.float16, "point_labels": torch.uint8}
TRAJ_INFO = "traj_info.json"
# Per-step action size of each hand's datasets (LEAP demos; G2D-Pretrain shards in the canonical Shadow space).
ACTION_DIMS = {"leap": LEAP_ACTION_DIM, "shadow": SHADOW_ACTION_DIM}


class DatasetError(DexcraftError):
    """A missing, truncated or foreign dataset folder."""


@dataclass
class Trajectory:
    """Steps gathered while an episode runs; ``to_tensordict`` adds the sub-goal labels and indices."""

    seed: int
    steps: list[dict[str, np.ndarray]] = field(default_factory=list)

    def add(self, obs: dict[str, np.ndarray], action: np.ndarray, info: dict[str, Any], tool_pose: np.ndarray,
            goal_pose: np.ndarray) -> None:
        """Record the observation a policy saw, the action it took and the signals after the step."""
        row = {key: np.asarray(value) for key, value in obs.items()}
        row["action"] = np.asarray(real_array(action), dtype=np.float32)
        for key in SIGNAL_KEYS:
            row[key] = np.asarray(bool(info[key]))
        row["stage"] = np.asarray(int(info["stage"]), dtype=np.int64)
        row["joint_position"] = np.asarray(info["joint_position"], dtype=np.float32)
        row["tool_pose"] = np.asarray(tool_pose, dtype=np.float32)
        row["goal_pose"] = np.asarray(goal_pose, dtype=np.float32)
        self.steps.append(row)

    def __len__(self) -> int:
        return len(self.steps)

    def to_tensordict(self, episode: int) -> TensorDict:
        """The steps as a TensorDict [T], with ``goal_hand_kp`` cut by the default sub-goal rule (a ``DemoWriter``
        relabels it with its dataset's rule)."""
        if not self.steps:
            raise ValueError("an empty trajectory cannot be stored")
        data = {key: np.stack([row[key] for row in self.steps]) for key in self.steps[0]}
        data["goal_hand_kp"] = subgoal_labels(data["hand_kp"], data["stage"]).astype(np.float32)
        length = len(self.steps)
        data["episode"] = np.full(length, episode, dtype=np.int64)
        data["step"] = np.arange(length, dtype=np.int64)
        done = np.zeros(length, dtype=bool)
        done[-1] = True
        data["done"] = done
        tensors = {}
        for key, value in data.items():
            tensor = torch.as_tensor(value)
            tensors[key] = tensor.to(STORED_DTYPES[key]) if key in STORED_DTYPES else tensor
        return TensorDict(tensors, batch_size=[length])


def _traj_name(index: int) -> str:
    return f"{TRAJ_PREFIX}{index:06d}"


def write_tensordict(td: TensorDict, folder: Path) -> None:
    """``td.memmap(folder)``'s files, with every byte written by ordinary writes rather than through a memory map.

    Each key's bytes go to ``KEY.memmap`` first (:func:`~dexcraft_pb.io.write_new_file`); ``memmap_like`` then
    lays tensordict's ``meta.json`` out over the files that are already whole, mapping but not writing them. The
    same bytes as ``memmap``, but a full disk is an ``OSError`` (ENOSPC) instead of a SIGBUS that kills the process.
    """
    folder.mkdir()
    leaves = dict(td.items(include_nested=True, leaves_only=True))
    for key, value in leaves.items():
        if not isinstance(key, str):
            raise ValueError(f"nested key {key!r}: a trajectory stores flat keys only")
        write_new_file(folder / f"{key}.memmap", value.contiguous().view(torch.uint8).numpy())
    like = td.memmap_like(folder, num_threads=0, existsok=True)
    for key, leaf in like.items(include_nested=True, leaves_only=True):
        # tensordict names its files otherwise: stop here (it reports absolute paths, the folder may be relative)
        if Path(leaf.filename).resolve() != (folder / f"{key}.memmap").resolve():
            raise RuntimeError(f"tensordict maps {key!r} from {leaf.filename}, not {key}.memmap")
    del like


def trajectory_bytes(obs_mode: str, steps: int, state_scale: float = 1.0) -> int:
    """About how many bytes a stored trajectory of ``steps`` steps in ``obs_mode`` takes (the free-space check
    before a run); ``state_scale`` scales the per-step state (Shadow pretraining rows are 28/22 of LEAP's)."""
    specs = observation_keys(obs_mode)
    per_step = sum(int(np.prod(spec.shape)) * (STORED_DTYPES[name].itemsize if name in STORED_DTYPES
                                               else spec.dtype.itemsize) for name, spec in specs.items())
    # action, tool and goal poses, joint position, goal_hand_kp (float32); stage, episode, step (int64); flags
    per_step += 4 * (LEAP_ACTION_DIM + 7 + 7 + 1 + 3 * N_KEYPOINTS) + 8 * 3 + len(SIGNAL_KEYS) + 1
    files = len(specs) + len(STEP_KEYS) + len(SIGNAL_KEYS) + 2  # + meta.json and traj_info.json
    return int(steps * per_step * state_scale) + files * 4096  # a file takes at least one 4 kB block


class DemoWriter:
    """Appends complete trajectories to a dataset folder; reopening the folder resumes it.

    The writer holds the folder's :class:`~dexcraft_pb.io.FolderLock` from construction until :meth:`close`
    (or the end of a ``with`` block, or its garbage collection): a second writer of the same folder waits for
    it, then resumes what it left, so no index is ever written twice. A trajectory that cannot be written (a
    full or read-only disk) is removed again and raises :class:`~dexcraft_pb.io.OutputError`; the folder then
    still holds its earlier trajectories and a ``meta.json`` that matches them.

    Args:
        root: the dataset folder (created if missing).
        meta: task, hand, source, obs_mode and anything else to record; must match an existing folder's.
        wait: wait for another writer of the folder (False: raise ``OutputError`` at once).
    """

    def __init__(self, root: str | os.PathLike[str], meta: dict[str, Any], wait: bool = True) -> None:
        self.root = Path(root)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise output_error(self.root, err, "create the dataset folder") from None
        self._merged_meta(meta)  # a folder of another task fails at once, not after waiting for its writer
        self._lock = FolderLock(self.root, wait=wait)
        try:
            for stale in self.root.glob(f"{TMP_PREFIX}*"):
                shutil.rmtree(stale, ignore_errors=True)  # a trajectory a killed writer never finished
            self.meta = self._merged_meta(meta)  # again under the lock: the last writer may have changed it
            self._write_meta()
        except BaseException:
            self._lock.release()
            raise

    def _merged_meta(self, meta: dict[str, Any]) -> dict[str, Any]:
        if not (self.root / "meta.json").exists():
            return {"format": FORMAT, "version": VERSION, "subgoals": DEFAULT_SUBGOAL_RULE, **meta}
        existing = read_meta(self.root)
        for key in ("task", "hand", "source", "obs_mode"):
            if key in meta and existing.get(key) != meta[key]:
                raise DatasetError(f"{self.root}: holds {key}={existing.get(key)!r}, not {meta[key]!r}")
        return {**existing, **meta}

    def close(self) -> None:
        """Release the folder to other writers (the writer cannot add after this)."""
        self._lock.release()

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def trajectory_names(self) -> list[str]:
        return sorted(p.name for p in self.root.glob(f"{TRAJ_PREFIX}*") if p.is_dir())

    def __len__(self) -> int:
        return len(self.trajectory_names())

    def seeds(self) -> list[int]:
        return list(self.meta.get("seeds", []))

    def add(self, trajectory: Trajectory, extra: dict[str, Any] | None = None) -> Path:
        """Write one complete trajectory (atomically) and update ``meta.json``."""
        if not self._lock.held:
            raise DatasetError(f"{self.root}: the writer was closed")
        index = len(self)
        final = self.root / _traj_name(index)
        tmp = self.root / f"{TMP_PREFIX}{index:06d}-{os.getpid()}"
        td = trajectory.to_tensordict(index)
        rule = subgoal_rule(self.meta)
        if rule != DEFAULT_SUBGOAL_RULE:  # the set was relabelled: new trajectories follow its rule
            td[GOAL_HAND_KP] = torch.as_tensor(rule_labels(td, rule))
        try:
            write_tensordict(td, tmp)
            (tmp / "traj_info.json").write_text(json.dumps({"seed": trajectory.seed, "length": len(trajectory),
                                                             **(extra or {})}))
            os.replace(tmp, final)
        except OSError as err:
            shutil.rmtree(tmp, ignore_errors=True)
            raise self._lost(index, err) from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            self._write_meta()
        except OSError as err:  # meta.json must match the folders: take the trajectory out again
            os.replace(final, tmp)
            shutil.rmtree(tmp, ignore_errors=True)
            raise self._lost(index, err) from None
        return final

    def _lost(self, index: int, err: OSError) -> OutputError:
        return OutputError(f"{self.root}: cannot write trajectory {index} ({err.strerror or err}); the dataset "
                           f"keeps its {index} complete trajectories, rerun to resume")

    def _write_meta(self) -> None:
        names = self.trajectory_names()
        infos = [read_traj_info(self.root / n) for n in names]
        lengths = [info["length"] for info in infos]
        seeds = [info["seed"] for info in infos]
        self.meta.update({"num_trajectories": len(names), "num_steps": int(sum(lengths)), "seeds": seeds})
        write_atomic(self.root / "meta.json", json.dumps(self.meta, indent=2) + "\n")

    def update_meta(self, **fields: Any) -> None:
        self.meta.update(fields)
        self._write_meta()


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_meta_fields(path: Path, meta: dict[str, Any]) -> None:
    """The fields the commands read have the types they expect (one line naming the first that does not)."""
    def bad(key: str, what: str) -> DatasetError:
        return DatasetError(f"{path}: {key} must be {what}, got {meta.get(key)!r}")

    if not isinstance(meta.get("task"), str):
        raise bad("task", "a task name")
    for key in ("hand", "source"):
        if key in meta and not isinstance(meta[key], str):
            raise bad(key, "a string")
    if "obs_mode" in meta and meta["obs_mode"] not in OBS_MODES:
        raise bad("obs_mode", f"one of {', '.join(OBS_MODES)}")
    if "subgoals" in meta and meta["subgoals"] not in SUBGOAL_RULES:
        raise bad("subgoals", f"one of {', '.join(SUBGOAL_RULES)}")
    for key in ("num_trajectories", "num_steps"):
        if (key == "num_trajectories" or key in meta) and not (_is_int(meta.get(key)) and meta[key] >= 0):
            raise bad(key, "an integer >= 0")
    for key in ("seeds", "attempted_seeds"):
        value = meta.get(key, [])
        if not (isinstance(value, list) and all(_is_int(v) and v >= 0 for v in value)):
            raise bad(key, "a list of integers >= 0")
    if len(meta.get("seeds", [])) != meta["num_trajectories"]:
        raise DatasetError(f"{path}: lists {len(meta.get('seeds', []))} seeds for {meta['num_trajectories']} "
                           "trajectories")
    for key in ("failure_reasons", "attempt_modes"):
        value = meta.get(key, {})
        if not (isinstance(value, dict) and all(_is_int(v) for v in value.values())):
            raise bad(key, "an object of counts")
    cpu_s = meta.get("generation_cpu_s", 0.0)
    if not (isinstance(cpu_s, (int, float)) and not isinstance(cpu_s, bool) and 0 <= cpu_s < float("inf")):
        raise bad("generation_cpu_s", "a number >= 0")


def read_meta(root: str | os.PathLike[str]) -> dict[str, Any]:
    """A dataset folder's ``meta.json``, checked for format, version and the types of the fields read from it."""
    root = Path(root)
    path = root / "meta.json"
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    if not path.is_file():
        raise DatasetError(f"{root}: not a dexcraft dataset (no meta.json)")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DatasetError(f"{path}: unreadable metadata ({err.msg if hasattr(err, 'msg') else err})") from None
    except OSError as err:
        raise DatasetError(f"{path}: unreadable metadata ({err.strerror})") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: not a dexcraft dataset's metadata (a JSON {type(meta).__name__}, not an "
                           "object)")
    if meta.get("format") != FORMAT:
        raise DatasetError(f"{root}: not a dexcraft demo dataset (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise DatasetError(f"{root}: dataset version {meta.get('version')!r}, this reader knows {VERSION}")
    _check_meta_fields(path, meta)
    return meta


def read_traj_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A trajectory folder's ``traj_info.json`` (its seed, length and what its writer added), checked."""
    file = Path(path) / TRAJ_INFO
    try:
        info = json.loads(file.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: incomplete trajectory (no {TRAJ_INFO})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise DatasetError(f"{file}: unreadable (not JSON)") from None
    if not isinstance(info, dict):
        raise DatasetError(f"{file}: not a JSON object")
    for key, low in (("seed", 0), ("length", 1)):
        if not (_is_int(info.get(key)) and info[key] >= low):
            raise DatasetError(f"{file}: {key} must be an integer >= {low}, got {info.get(key)!r}")
    return info


def _check_file_sizes(path: Path) -> None:
    """Every memmap file holds exactly the bytes its recorded shape and dtype need (else it was truncated)."""
    try:
        meta = json.loads((path / "meta.json").read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise DatasetError(f"{path}: truncated or corrupt trajectory (no readable meta.json)") from None
    if not isinstance(meta, dict):
        raise DatasetError(f"{path}: truncated or corrupt trajectory (meta.json is not an object)")
    for key, entry in meta.items():
        if not isinstance(entry, dict) or "shape" not in entry or "dtype" not in entry:
            continue
        dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."), None)
        if not isinstance(dtype, torch.dtype):
            raise DatasetError(f"{path}: unknown dtype {entry['dtype']!r} for {key!r}")
        shape = entry["shape"]
        if not (isinstance(shape, list) and all(_is_int(n) and n >= 0 for n in shape)):
            raise DatasetError(f"{path}: bad shape {shape!r} for {key!r}")
        expected = int(np.prod(shape)) * torch.empty((), dtype=dtype).element_size()
        file = path / f"{key}.memmap"
        if not file.is_file() or file.stat().st_size != expected:
            raise DatasetError(f"{path}: truncated or corrupt trajectory ({key}.memmap)")


def _check_arrays(path: Path, td: TensorDict, hand: Any, length: int) -> None:
    """The stored arrays hold what the readers assume: the recorded length, real and finite numbers, the
    contract's per-step shapes (``keys``; actions of the dataset's hand) and stage ids in range."""
    if td.batch_size[0] != length:
        raise DatasetError(f"{path}: {td.batch_size[0]} steps stored, {TRAJ_INFO} records {length}")
    for key, value in td.items():
        if value.is_complex():
            raise DatasetError(f"{path}: {key} holds complex numbers ({value.dtype})")
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise DatasetError(f"{path}: {key} holds NaN or inf")
    shapes = {ACTION: (ACTION_DIMS[hand],)} if hand in ACTION_DIMS else {}
    if hand == "leap":
        shapes.update({key: spec.shape for key, spec in observation_keys("all").items()})
    present = set(td.keys())
    for key, shape in shapes.items():
        if key in present and tuple(td[key].shape[1:]) != shape:
            raise DatasetError(f"{path}: {key} has per-step shape {tuple(td[key].shape[1:])}, expected {shape}")
    if STAGE in present:
        stage = td[STAGE]
        if stage.is_floating_point() or stage.dtype == torch.bool or bool(((stage < 0) | (stage >= N_STAGES)).any()):
            raise DatasetError(f"{path}: {STAGE} must hold stage ids 0..{N_STAGES - 1}")


class DemoDataset:
    """A validated dataset folder: metadata, per-trajectory access, and one concatenated TensorDict."""

    def __init__(self, root: str | os.PathLike[str], required_keys: tuple[str, ...] = ()) -> None:
        self.root = Path(root)
        self.meta = read_meta(self.root)
        self.names = sorted(p.name for p in self.root.glob(f"{TRAJ_PREFIX}*") if p.is_dir())
        if len(self.names) != self.meta.get("num_trajectories"):
            raise DatasetError(f"{self.root}: meta.json lists {self.meta.get('num_trajectories')} trajectories, "
                               f"the folder holds {len(self.names)}")
        expected = [_traj_name(i) for i in range(len(self.names))]
        if self.names != expected:
            wrong = next(name for name, want in zip(self.names, expected, strict=True) if name != want)
            raise DatasetError(f"{self.root}: trajectory folders are not numbered 0..{len(expected) - 1} ({wrong})")
        self.required_keys = tuple(dict.fromkeys(STEP_KEYS + tuple(required_keys)))

    def __len__(self) -> int:
        return len(self.names)

    def head(self, count: int) -> DemoDataset:
        """The first ``count`` trajectories in stored order, as a dataset of their own (a view: nothing is copied
        or read). Budgets cut from one set this way are nested: the first 20 are the first 20 of the first 50."""
        if not 1 <= count <= len(self):
            raise DatasetError(f"{self.root}: holds {len(self)} trajectories, not the {count} asked for")
        view = copy.copy(self)
        view.names = self.names[:count]
        view.meta = {**self.meta, "num_trajectories": count, "seeds": list(self.meta.get("seeds", []))[:count],
                     "num_steps": sum(view.lengths())}
        return view

    def trajectory(self, index: int) -> TensorDict:
        """Trajectory ``index`` as a float32 TensorDict [T] (memmapped files read into memory)."""
        path = self.root / self.names[index]
        info = read_traj_info(path)
        _check_file_sizes(path)
        try:
            td = TensorDict.load_memmap(path)
            td = td.to_tensordict()  # reads every file: a truncated one fails here, not later in training
        except (RuntimeError, ValueError, OSError, KeyError, TypeError, AttributeError, json.JSONDecodeError) as err:
            raise DatasetError(f"{path}: truncated or corrupt trajectory ({type(err).__name__})") from None
        present = set(td.keys())  # TensorDict has no `in` membership test
        missing = [key for key in self.required_keys if key not in present]
        if missing:
            raise DatasetError(f"{path}: missing keys {missing}")
        _check_arrays(path, td, self.meta.get("hand"), info["length"])
        for key in STORED_DTYPES:
            if key in present:
                td[key] = td[key].to(torch.float32)
        return td

    def validate(self) -> DemoDataset:
        """Read every trajectory once (a command that writes elsewhere checks its whole input first)."""
        for index in range(len(self)):
            self.trajectory(index)
        return self

    def __iter__(self) -> Iterator[TensorDict]:
        for i in range(len(self)):
            yield self.trajectory(i)

    def load_all(self) -> TensorDict:
        """All trajectories concatenated along time, [sum T]."""
        if not self.names:
            raise DatasetError(f"{self.root}: the dataset holds no trajectories")
        return torch.cat(list(self), dim=0)

    def lengths(self) -> list[int]:
        return [read_traj_info(self.root / n)["length"] for n in self.names]

    def bytes_on_disk(self) -> int:
        return sum(f.stat().st_size for f in self.root.rglob("*") if f.is_file())


def subgoal_rule(meta: dict[str, Any]) -> str:
    """The rule a dataset's ``goal_hand_kp`` was cut with (folders from before the key: the default)."""
    return str(meta.get("subgoals", DEFAULT_SUBGOAL_RULE))


def rule_labels(td: TensorDict, rule: str) -> np.ndarray:
    """(T, K, 3) float32 ``goal_hand_kp`` of one trajectory under sub-goal ``rule``, from its stored hand keypoints,
    stages and tool and goal poses (how both the writer and ``relabel_subgoals`` cut them)."""
    return subgoal_labels(td["hand_kp"].numpy(), td["stage"].numpy(), rule, td["tool_pose"].numpy(),
                          td["goal_pose"].numpy()).astype(np.float32)


def relabel_subgoals(root: str | os.PathLike[str], rule: str = DEFAULT_SUBGOAL_RULE) -> int:
    """Recompute every trajectory's ``goal_hand_kp`` under ``rule`` (``subgoals.SUBGOAL_RULES``) from the stored
    hand keypoints, stages and tool and goal poses, in place; returns how many trajectories changed.

    Each label file is rewritten under a temporary name and renamed over the old one, so a killed run leaves
    every trajectory with either its old or its new labels, and rerunning it finishes the job. The folder's
    writer lock is held throughout (another writer of the folder is waited for); a label file that cannot be
    written (a full disk) is removed again and raises :class:`~dexcraft_pb.io.OutputError`.
    """
    if rule not in SUBGOAL_RULES:
        raise DatasetError(f"unknown sub-goal rule {rule!r}; rules: {', '.join(SUBGOAL_RULES)}")
    DemoDataset(root)  # a missing or foreign folder fails before anything is locked or written
    with FolderLock(root):
        dataset = DemoDataset(root)  # again under the lock: another writer may have added to it
        # Every trajectory is read and labelled before the first file is replaced: a bad one stops the command
        # with the folder as it was.
        relabelled = []
        for index, name in enumerate(dataset.names):
            td = dataset.trajectory(index)
            labels = rule_labels(td, rule)
            old = td["goal_hand_kp"].numpy()
            if labels.shape != old.shape:
                raise DatasetError(f"{dataset.root / name}: goal_hand_kp is {old.shape}, the labels are "
                                   f"{labels.shape}")
            if not np.array_equal(labels, old):
                relabelled.append((index, name, labels))
        for index, name, labels in relabelled:
            path = dataset.root / name / f"{GOAL_HAND_KP}.memmap"
            tmp = path.with_name(f"{TMP_PREFIX}{path.name}")
            try:
                tmp.write_bytes(np.ascontiguousarray(labels).tobytes())
                os.replace(tmp, path)
            except OSError as err:
                tmp.unlink(missing_ok=True)
                raise OutputError(f"{dataset.root}: cannot write the labels of trajectory {index} "
                                  f"({err.strerror or err}); rerun to finish the relabelling") from None
        changed = len(relabelled)
        write_atomic(dataset.root / "meta.json", json.dumps({**dataset.meta, "subgoals": rule}, indent=2) + "\n")
    return changed
