"""Statistics of a G2D-Pretrain folder (``dexcraft pretrain-data stats``): the paper's Table 10 and Figs. 9-10.

- grasp-type counts of the stored trajectories (Table 10) and acceptance rates, overall and per type, with the
  rejection reasons;
- size on disk: bytes per trajectory as the files' lengths (what ``demos inspect`` reports) and as allocated
  blocks (every memmap file takes at least one 4 KiB block on most file systems);
- workspace bounds of the palm and of the object over all stored steps;
- point-cloud statistics from a sample of frames (re-rendered unless stored): per-axis histograms (Fig. 9) and
  x-y / x-z projections (Fig. 10), written as PNGs, optionally against a downstream demo dataset;
- throughput from the runs log: valid trajectories per core-hour.

Acceptance: ``acceptance_rate`` counts the attempts that reached the physics pipeline (a grasp existed:
every reason but ``synthesis_failed``, ``unplaceable`` and ``no_object``); ``overall_acceptance_rate`` counts
every attempt.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.pretrain.attempt import NO_GRASP_REASONS
from dexcraft_pb.pretrain.folder import ATTEMPTS_FILE, RUNS_FILE, read_pretrain_meta
from dexcraft_pb.pretrain.grasp_types import g2d_pretrain_types, grasp_type
from dexcraft_pb.pretrain.reader import PretrainDataset

_AXES = ("x", "y", "z")


# The fields of an attempts-log row that the statistics read, with their types.
_ATTEMPT_FIELDS = {"accepted": bool, "reason": str, "grasp_type": str}


def _attempt_row(row: Any) -> bool:
    return isinstance(row, dict) and all(isinstance(row.get(k), t) for k, t in _ATTEMPT_FIELDS.items())


def _run_row(row: Any) -> bool:
    return isinstance(row, dict) and all(
        row.get(k) is None or (isinstance(row[k], (int, float)) and not isinstance(row[k], bool))
        for k in ("cpu_s", "wall_s", "workers", "accepted"))


def _read_jsonl(path: Path, usable: Callable[[Any], bool]) -> tuple[list[dict[str, Any]], int]:
    """(the usable rows, how many lines were skipped): a line cut off by a kill (the generator trims it on its
    next run), or one that is not a JSON object with the fields read, is counted and left out."""
    if not path.is_file():
        return [], 0
    rows, skipped = [], 0
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError):
        raise DexcraftError(f"{path}: unreadable log") from None
    for line in text.splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            row = None
        if usable(row):
            rows.append(row)
        else:
            skipped += 1
    return rows, skipped


def _bytes(paths: Iterable[Path]) -> tuple[int, int]:
    """(apparent bytes, allocated bytes) of the files under ``paths``."""
    apparent = allocated = 0
    for root in paths:
        for f in root.rglob("*"):
            if f.is_file():
                st = f.stat()
                apparent += st.st_size
                allocated += getattr(st, "st_blocks", 0) * 512 or st.st_size
    return apparent, allocated


def _bounds(values: np.ndarray) -> dict[str, Any]:
    if len(values) == 0:
        return {}
    values = np.asarray(values, dtype=np.float64)  # float32 would print as 0.035599999129...
    return {
        "min": np.round(values.min(0), 4).tolist(),
        "max": np.round(values.max(0), 4).tolist(),
        "p01": np.round(np.percentile(values, 1, axis=0), 4).tolist(),
        "p99": np.round(np.percentile(values, 99, axis=0), 4).tolist(),
        "mean": np.round(values.mean(0), 4).tolist(),
    }


def _rate(accepted: int, tried: int) -> float | None:
    return round(accepted / tried, 4) if tried else None


def acceptance(attempts: list[dict[str, Any]]) -> dict[str, Any]:
    """Acceptance overall and per grasp type, and rejection reasons (see the module docstring)."""
    tried = [row for row in attempts if row["reason"] not in NO_GRASP_REASONS]
    accepted = [row for row in attempts if row["accepted"]]
    reasons = Counter(row["reason"] for row in attempts if not row["accepted"])
    per_type: dict[str, dict[str, Any]] = {}
    for name in sorted({row["grasp_type"] for row in attempts}, key=_type_order):
        rows = [row for row in attempts if row["grasp_type"] == name]
        rows_tried = [row for row in rows if row["reason"] not in NO_GRASP_REASONS]
        ok = sum(1 for row in rows if row["accepted"])
        per_type[name] = {
            "attempts": len(rows),
            "tried": len(rows_tried),
            "accepted": ok,
            "acceptance_rate": _rate(ok, len(rows_tried)),
            "rejections": dict(sorted(Counter(row["reason"] for row in rows if not row["accepted"]).items())),
        }
    return {
        "num_attempts": len(attempts),
        "num_tried": len(tried),
        "acceptance_rate": _rate(len(accepted), len(tried)),
        "overall_acceptance_rate": _rate(len(accepted), len(attempts)),
        "rejection_reasons": dict(sorted(reasons.items())),
        "per_type": per_type,
    }


def _type_order(name: str) -> tuple[int, str]:
    try:
        return grasp_type(name).id, name
    except Exception:  # an unknown name sorts last
        return 10_000, name


def grasp_type_counts(attempts: list[dict[str, Any]]) -> dict[str, int]:
    """Stored trajectories per grasp type: every type of the paper's Table 10 (zeros included), then others."""
    counts = Counter(row["grasp_type"] for row in attempts if row["accepted"])
    out = {gt.name: int(counts.get(gt.name, 0)) for gt in g2d_pretrain_types()}
    for name in sorted(set(counts) - set(out), key=_type_order):
        out[name] = int(counts[name])
    return out


def _sample_clouds(dataset: PretrainDataset, max_trajectories: int, frames_per_trajectory: int,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) and labels (M, 2) from evenly spaced frames of randomly chosen trajectories."""
    if len(dataset) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 2), np.float32)
    chosen = sorted(rng.choice(len(dataset), size=min(max_trajectories, len(dataset)), replace=False).tolist())
    points, labels = [], []
    for index in chosen:
        td = dataset.stored(index)
        length = td.batch_size[0]
        frames = np.unique(np.linspace(0, length - 1, frames_per_trajectory).round().astype(int))
        present = set(td.keys())
        if "pointcloud" in present:
            p, lab = td["pointcloud"].numpy()[frames], td["point_labels"].numpy()[frames]
        else:
            p, lab = dataset.render(index, td["qpos"].numpy()[frames], td["tool_pose"].numpy()[frames])
        points.append(p.reshape(-1, 3))
        labels.append(lab.reshape(-1, 2))
    return np.concatenate(points), np.concatenate(labels)


def _demo_clouds(root: str | Path, max_trajectories: int, frames_per_trajectory: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    from dexcraft_pb.demos.dataset import DemoDataset

    demos = DemoDataset(root)
    if len(demos) == 0:
        raise DexcraftError(f"{root}: the comparison dataset holds no trajectories")
    chosen = sorted(rng.choice(len(demos), size=min(max_trajectories, len(demos)), replace=False).tolist())
    points, labels = [], []
    for index in chosen:
        td = demos.trajectory(index)
        if "pointcloud" not in set(td.keys()):
            raise DexcraftError(f"{root}: the comparison dataset stores no point clouds")
        length = td.batch_size[0]
        frames = np.unique(np.linspace(0, length - 1, frames_per_trajectory).round().astype(int))
        points.append(td["pointcloud"].numpy()[frames].reshape(-1, 3))
        labels.append(td["point_labels"].numpy()[frames].reshape(-1, 2))
    return np.concatenate(points), np.concatenate(labels)


def _cloud_summary(points: np.ndarray, labels: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {"num_points": len(points)}
    for name, column in (("object", 0), ("hand", 1)):
        mask = labels[:, column] > 0.5
        part = points[mask]
        out[name] = {"fraction": round(float(mask.mean()), 4) if len(mask) else 0.0, **_bounds(part)}
        if len(part):
            out[name]["std"] = np.round(part.std(0), 4).tolist()
    return out


def _figures(out_dir: Path, points: np.ndarray, labels: np.ndarray, compare: tuple[np.ndarray, np.ndarray] | None,
             counts: dict[str, int]) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    sets = [("G2D-Pretrain", points, labels)]
    if compare is not None:
        sets.append(("downstream", *compare))
    paths = {}

    fig, axes = plt.subplots(2, 3, figsize=(12, 6), constrained_layout=True)
    for row, (part, column) in enumerate((("object", 0), ("hand", 1))):
        for axis in range(3):
            ax = axes[row, axis]
            for name, p, lab in sets:
                values = p[lab[:, column] > 0.5, axis]
                if len(values):
                    ax.hist(values, bins=60, density=True, histtype="step", label=name)
            ax.set_title(f"{part} points, {_AXES[axis]} (m)")
    axes[0, 0].legend()
    fig.suptitle("Point-cloud statistics")
    paths["pcd_hist"] = str(out_dir / "pcd_hist.png")
    fig.savefig(paths["pcd_hist"], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(len(sets), 2, figsize=(10, 4.5 * len(sets)), squeeze=False, constrained_layout=True)
    for row, (name, p, lab) in enumerate(sets):
        for col, (a, b) in enumerate(((0, 1), (0, 2))):
            ax = axes[row, col]
            for column, colour, part in ((1, "tab:blue", "hand"), (0, "tab:orange", "object")):
                sel = p[lab[:, column] > 0.5]
                ax.scatter(sel[:, a], sel[:, b], s=0.3, alpha=0.15, c=colour, label=part, rasterized=True)
            ax.set_xlabel(f"{_AXES[a]} (m)")
            ax.set_ylabel(f"{_AXES[b]} (m)")
            ax.set_aspect("equal")
            ax.set_title(f"{name}: {_AXES[a]}-{_AXES[b]} projection")
        axes[row, 0].legend(markerscale=20)
    paths["workspace"] = str(out_dir / "workspace_proj.png")
    fig.savefig(paths["workspace"], dpi=110)
    plt.close(fig)

    names = list(counts)
    fig, ax = plt.subplots(figsize=(8, 0.25 * len(names) + 1), constrained_layout=True)
    ax.barh(range(len(names)), [counts[n] for n in names])
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("trajectories")
    ax.set_title("Trajectories per grasp type")
    paths["grasp_types"] = str(out_dir / "grasp_types.png")
    fig.savefig(paths["grasp_types"], dpi=110)
    plt.close(fig)
    return paths


def dataset_stats(root: str | Path, figures: str | Path | None = None, cloud_trajectories: int = 24,
                  cloud_frames: int = 3, compare: str | Path | None = None, max_trajectories: int = 5000,
                  seed: int = 0) -> dict[str, Any]:
    """Everything ``pretrain-data stats`` reports (see the module docstring).

    Args:
        root: the G2D-Pretrain folder.
        figures: where the PNGs go (None: no figures).
        cloud_trajectories, cloud_frames: the point-cloud sample (trajectories x evenly spaced frames).
        compare: a downstream demo dataset with point clouds to draw against (the paper's comparison).
        max_trajectories: at most this many trajectories are read for the workspace bounds.
        seed: for the samples.
    """
    root = Path(root)
    meta = read_pretrain_meta(root)
    attempts, skipped_attempts = _read_jsonl(root / ATTEMPTS_FILE, _attempt_row)
    runs, skipped_runs = _read_jsonl(root / RUNS_FILE, _run_row)
    dataset = PretrainDataset(root, pointcloud=False)
    rng = np.random.default_rng(seed)
    try:
        n = len(dataset)
        lengths = [info["length"] for info in (dataset.info(i) for i in range(n))]
        shard_dirs = [root / name for name in meta["shards"]]
        apparent, allocated = _bytes(shard_dirs)
        total_apparent, total_allocated = _bytes([root])
        palm, obj, starts, ends = [], [], [], []
        read = sorted(rng.choice(n, size=min(n, max_trajectories), replace=False).tolist()) if n else []
        for index in read:
            td = dataset.stored(index)
            palm.append(td["eef_pose"][:, :3].numpy())
            tool = td["tool_pose"][:, :3].numpy()
            obj.append(tool)
            starts.append(tool[0])
            ends.append(tool[-1])
        points, labels = _sample_clouds(dataset, cloud_trajectories, cloud_frames, rng)
        compared = _demo_clouds(compare, cloud_trajectories, cloud_frames, rng) if compare is not None else None
    finally:
        dataset.close()
    counts = grasp_type_counts(attempts)
    cpu_s = sum(float(run.get("cpu_s") or 0.0) for run in runs)
    wall_core_s = sum(float(run.get("wall_s") or 0.0) * int(run.get("workers") or 1) for run in runs)
    run_accepted = sum(int(run.get("accepted") or 0) for run in runs)
    summary: dict[str, Any] = {
        "root": str(root),
        "source": meta["generation"]["source"],
        "approach_only": meta["generation"]["approach_only"],
        "pointcloud": meta["pointcloud"],
        "num_trajectories": n,
        "num_steps": int(sum(lengths)),
        "mean_length": round(float(np.mean(lengths)), 2) if lengths else 0.0,
        "min_length": int(min(lengths)) if lengths else 0,
        "max_length": int(max(lengths)) if lengths else 0,
        **acceptance(attempts),
        "grasp_type_counts": counts,
        "bytes_on_disk": total_apparent,
        "allocated_bytes_on_disk": total_allocated,
        "bytes_per_trajectory": apparent // n if n else 0,
        "allocated_bytes_per_trajectory": allocated // n if n else 0,
        "bytes_per_step": round(apparent / max(sum(lengths), 1), 1),
        "workspace": {
            "palm": _bounds(np.concatenate(palm)) if palm else {},
            "object": _bounds(np.concatenate(obj)) if obj else {},
            "object_start": _bounds(np.array(starts)) if starts else {},
            "object_end": _bounds(np.array(ends)) if ends else {},
            "trajectories_read": len(read),
        },
        "pointcloud_stats": _cloud_summary(points, labels),
        "runs": len(runs),
        "cpu_hours": round(cpu_s / 3600.0, 4),
        "trajectories_per_core_hour": round(run_accepted / (cpu_s / 3600.0), 1) if cpu_s > 0 else None,
        "trajectories_per_wall_core_hour": round(run_accepted / (wall_core_s / 3600.0), 1) if wall_core_s else None,
    }
    skipped = {name: n for name, n in ((ATTEMPTS_FILE, skipped_attempts), (RUNS_FILE, skipped_runs)) if n}
    if skipped:  # counted around, so said (the CLI repeats it on stderr)
        summary["skipped_lines"] = skipped
    if compared is not None:
        summary["compare"] = {"root": str(compare), "pointcloud_stats": _cloud_summary(*compared)}
    if figures is not None:
        summary["figures"] = _figures(Path(figures), points, labels, compared, counts)
    return summary


def format_table(summary: dict[str, Any]) -> str:
    """Table 10's layout: grasp types in two columns with their trajectory counts and acceptance."""
    per_type = summary["per_type"]
    rows = []
    for name, count in summary["grasp_type_counts"].items():
        rate = per_type.get(name, {}).get("acceptance_rate")
        rows.append(f"{name:<28s}{count:>7d}  {'' if rate is None else f'{rate:>4.0%}':>5s}")
    half = (len(rows) + 1) // 2
    left, right = rows[:half], rows[half:]
    header = f"{'grasp type':<28s}{'# traj':>7s}  {'acc':>5s}"
    lines = [f"{header}    {header}"]
    for i in range(half):
        lines.append(f"{left[i]}    {right[i] if i < len(right) else ''}".rstrip())
    lines.append(f"{'total':<28s}{summary['num_trajectories']:>7d}")
    return "\n".join(lines)
