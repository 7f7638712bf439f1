"""The shard writer: a G2D-Pretrain folder as the parent process writes it, attempt by attempt, resumable.

Outcomes are written strictly in attempt order. A trajectory is renamed into place whole (``DemoWriter``) and
logged after; a trajectory whose log line was lost to a ``kill -9`` is recognised by the attempt index in its
``traj_info.json``, and a log line cut off by a kill is dropped, so a rerun continues at the first attempt not
yet written.

The store holds the folder's writer lock (``dexcraft_pb.io.FolderLock``) from opening to :meth:`PretrainStore.close`:
a second generation into the same folder waits for the first, then resumes it, so no attempt is written twice. A
write that fails (a full or read-only disk) takes its partial item out again and raises ``OutputError``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.dataset import DemoWriter, Trajectory, trajectory_bytes
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import LOCK_NAME, FolderLock, output_error, write_atomic
from dexcraft_pb.pretrain.attempt import NO_GRASP_REASONS
from dexcraft_pb.pretrain.folder import (
    ATTEMPTS_FILE,
    FORMAT,
    KEY_DOCS,
    META_FILE,
    OBJECTS_DIR,
    RUNS_FILE,
    SHARD_PREFIX,
    TASK_NAME,
    VERSION,
    GenerationError,
    read_pretrain_meta,
    shard_name,
)
from dexcraft_pb.pretrain.tasks import AttemptResult

# Steps an accepted trajectory has at most (approach, squeeze, lift and holds; ~90 measured), for the size estimate.
MAX_TRAJECTORY_STEPS = 300


def first_trajectory_bytes(store_pointcloud: bool) -> int:
    """About the size of the first trajectory a generation writes (the free-space check before it runs)."""
    return trajectory_bytes("pointcloud" if store_pointcloud else "state", MAX_TRAJECTORY_STEPS, state_scale=28 / 22)


class _PretrainTrajectory(Trajectory):
    """A finished trajectory in the demo writer's format, numbered by its index in the whole dataset."""

    def __init__(self, seed: int, steps: dict[str, np.ndarray], episode: int) -> None:
        length = len(next(iter(steps.values())))
        super().__init__(seed=seed, steps=[{k: v[t] for k, v in steps.items()} for t in range(length)])
        self.episode = episode

    def to_tensordict(self, episode: int) -> Any:  # the shard-local index is ignored: ids are global
        return super().to_tensordict(self.episode)


def _read_attempts(path: Path) -> list[dict[str, Any]]:
    """The attempts log; a line cut off by a kill is dropped (and the file trimmed back to whole lines)."""
    if not path.exists():
        return []
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    if keep != len(data):
        with path.open("r+b") as handle:
            handle.truncate(keep)
    rows = []
    for number, line in enumerate(data[:keep].splitlines(), start=1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise DexcraftError(f"{path}: line {number} is not JSON (the log is corrupt)") from None
    for i, row in enumerate(rows):
        if row.get("attempt") != i:
            raise DexcraftError(f"{path}: line {i + 1} records attempt {row.get('attempt')}, expected {i}")
    return rows


class PretrainStore:
    """The dataset folder as the parent process writes it: shards, attempts log, metadata.

    Args:
        root: the folder.
        identity: the generation settings; an existing folder must hold the same.
        num_requested: the target count (recorded; a later run may raise it).
    """

    def __init__(self, root: str | Path, identity: dict[str, Any], num_requested: int) -> None:
        self.root = Path(root)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise output_error(self.root, err, "create the dataset folder") from None
        self._lock = FolderLock(self.root)
        self._writer: DemoWriter | None = None
        try:
            self._open(identity, num_requested)
        except BaseException:
            self._release()
            raise

    def _open(self, identity: dict[str, Any], num_requested: int) -> None:
        meta_path = self.root / META_FILE
        if meta_path.exists():
            meta = read_pretrain_meta(self.root)
            if meta["generation"] != identity:
                diff = sorted(k for k in identity if meta["generation"].get(k) != identity[k])
                raise GenerationError(f"{self.root}: holds a generation with other settings ({', '.join(diff)}); "
                                      "rerun with the same settings to resume, or use a new --out")
        elif any(p.name != LOCK_NAME for p in self.root.iterdir()):
            raise GenerationError(f"{self.root}: exists and is not a G2D-Pretrain folder (no {META_FILE})")
        self.identity = identity
        self.shard_size = int(identity["shard_size"])
        self.num_requested = num_requested
        (self.root / OBJECTS_DIR).mkdir(parents=True, exist_ok=True)
        self.attempts = _read_attempts(self.root / ATTEMPTS_FILE)
        self._writer_shard = -1
        self._reconcile()
        shards = sorted(p for p in self.root.glob(f"{SHARD_PREFIX}*") if p.is_dir())
        if shards:
            # Reopening the last shard drops a half-written trajectory and recounts its meta.json, which a
            # kill between a trajectory's rename and the meta update leaves one behind.
            self._shard_writer((len(shards) - 1) * self.shard_size)
        self._write_meta()

    # ---- counts

    @property
    def num_attempts(self) -> int:
        return len(self.attempts)

    @property
    def num_accepted(self) -> int:
        return sum(1 for row in self.attempts if row["accepted"])

    @property
    def num_tried(self) -> int:
        """Attempts whose grasp reached the physics pipeline."""
        return sum(1 for row in self.attempts if row["reason"] not in NO_GRASP_REASONS)

    # ---- crash recovery

    def _trajectory_infos(self) -> list[dict[str, Any]]:
        infos = []
        for shard in sorted(self.root.glob(f"{SHARD_PREFIX}*")):
            for traj in sorted(shard.glob("traj_*")):
                info_path = traj / "traj_info.json"
                if info_path.is_file():
                    infos.append(json.loads(info_path.read_text()))
        return infos

    def _reconcile(self) -> None:
        """Bring the log and the shards into agreement after a kill (each writes whole items only)."""
        logged = {row["trajectory"] for row in self.attempts if row["accepted"]}
        for info in self._trajectory_infos():
            if info["trajectory"] in logged:
                continue
            # Written, then killed before its log line: that can only be the next attempt.
            if info["attempt"] != self.num_attempts or info["trajectory"] != self.num_accepted:
                raise DexcraftError(f"{self.root}: trajectory {info['trajectory']} (attempt {info['attempt']}) "
                                    f"is not in {ATTEMPTS_FILE}, which ends at attempt {self.num_attempts - 1}")
            self._append_log(_log_row(info["attempt"], True, "", info["grasp_type"], info["source"],
                                      info["trajectory"], info["length"]))

    # ---- writing

    def _append_log(self, row: dict[str, Any]) -> None:
        _append_line(self.root / ATTEMPTS_FILE, row)
        self.attempts.append(row)

    def _shard_writer(self, index: int) -> DemoWriter:
        shard = index // self.shard_size
        if self._writer is None or self._writer_shard != shard:
            meta = {"task": TASK_NAME, "hand": "shadow", "source": f"g2d-pretrain/{self.identity['source']}",
                    "obs_mode": "pointcloud" if self.identity["store_pointcloud"] else "state",
                    "pointcloud": "stored float16" if self.identity["store_pointcloud"] else "regenerate",
                    "shard": shard}
            if self._writer is not None:
                self._writer.close()
            self._writer = DemoWriter(self.root / shard_name(shard), meta)
            self._writer_shard = shard
        return self._writer

    def add(self, result: AttemptResult) -> bool:
        """Write one attempt's outcome (the next in order); returns whether it was accepted."""
        if result.attempt != self.num_attempts:
            raise DexcraftError(f"attempt {result.attempt} written out of order (next is {self.num_attempts})")
        outcome = result.outcome
        gtype = str(outcome.info.get("grasp_type", "unknown"))
        if not outcome.accepted or outcome.steps is None:
            self._append_log(_log_row(result.attempt, False, outcome.reason, gtype, result.source, None, None))
            self._write_meta()
            return False
        index = self.num_accepted
        spec = outcome.info.get("object", {})
        if spec.get("type") == "mesh" and result.object_file is not None:
            target = self.root / spec["file"]
            if not target.exists():  # before the trajectory: a stored trajectory always finds its mesh
                write_atomic(target, Path(result.object_file).read_text())
        writer = self._shard_writer(index)
        length = len(outcome.steps["action"])
        info = {k: v for k, v in outcome.info.items() if k != "traceback"}
        extra = {**info, "attempt": result.attempt, "trajectory": index, "source": result.source, "length": length}
        writer.add(_PretrainTrajectory(result.seed, outcome.steps, index), extra=extra)
        self._append_log(_log_row(result.attempt, True, "", gtype, result.source, index, length))
        self._write_meta()
        return True

    def _write_meta(self) -> None:
        shards = sorted(p.name for p in self.root.glob(f"{SHARD_PREFIX}*") if p.is_dir())
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "task": TASK_NAME,
            "hand": "shadow",
            "generation": self.identity,
            "num_requested": self.num_requested,
            "num_trajectories": self.num_accepted,
            "num_attempts": self.num_attempts,
            "shards": shards,
            "pointcloud": "stored float16" if self.identity["store_pointcloud"] else "regenerate",
            "keys": KEY_DOCS,
        }
        write_atomic(self.root / META_FILE, json.dumps(meta, indent=2, sort_keys=True) + "\n")

    def close(self) -> None:
        """Write the metadata and give the folder up to other writers."""
        try:
            self._write_meta()
        finally:
            self._release()

    def _release(self) -> None:
        if self._writer is not None:
            self._writer.close()
        self._lock.release()

    def log_run(self, run: dict[str, Any]) -> None:
        _append_line(self.root / RUNS_FILE, run)


def _append_line(path: Path, row: dict[str, Any]) -> None:
    """Append ``row`` as one JSON line; a line a full disk cut off is taken out again (``OutputError``)."""
    line = memoryview((json.dumps(row, sort_keys=True) + "\n").encode())
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as err:
        raise output_error(path, err) from None
    try:
        start = os.lseek(fd, 0, os.SEEK_END)
        try:
            while line:
                line = line[os.write(fd, line):]
        except OSError as err:
            os.ftruncate(fd, start)
            raise output_error(path, err) from None
    finally:
        os.close(fd)


def _log_row(attempt: int, accepted: bool, reason: str, gtype: str, source: str, trajectory: int | None,
             length: int | None) -> dict[str, Any]:
    return {"attempt": attempt, "accepted": accepted, "reason": reason, "grasp_type": gtype, "source": source,
            "trajectory": trajectory, "length": length}
