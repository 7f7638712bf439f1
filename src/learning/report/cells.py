"""Reading evaluations into table cells: one cell per (method, task, demonstration budget).

An evaluation is an ``eval_info.json`` written by ``dexcraft eval``; its method, task and run folder are in the
file, and the run's ``run.json`` (written by ``dexcraft train``) gives the number of demos and the training seed.
Evaluations of one trained run on several seed ranges pool their episodes; runs trained with different seeds
are a cell's seeds: the cell reports their mean and spread, and the Wilson interval of the pooled episodes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from statistics import mean
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import STAGE_NAMES
from learning.eval.rollout import wilson_interval
from learning.report.paper import paper_success

# The stage rates a report shows, in the order the stages happen ("held": the tool off its support, in hand).
STAGE_RATE_ORDER = (STAGE_NAMES[0], "held", *STAGE_NAMES[1:])


@dataclass
class SeedResult:
    """The episodes of one trained run (one training seed) of a cell."""

    seed: int
    episodes: int = 0
    successes: int = 0
    stage_counts: dict[str, float] = field(default_factory=dict)

    @property
    def pc_success(self) -> float:
        return 100.0 * self.successes / self.episodes if self.episodes else 0.0


@dataclass
class Cell:
    method: str
    task: str
    demos: int
    seeds: dict[int, SeedResult] = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return sum(s.episodes for s in self.seeds.values())

    @property
    def pc_success(self) -> float:
        """The mean over training seeds of each seed's success rate (%)."""
        return mean(s.pc_success for s in self.seeds.values())

    @property
    def ci95(self) -> tuple[float, float]:
        lo, hi = wilson_interval(sum(s.successes for s in self.seeds.values()), self.episodes)
        return 100.0 * lo, 100.0 * hi

    @property
    def spread(self) -> tuple[float, float]:
        rates = [s.pc_success for s in self.seeds.values()]
        return min(rates), max(rates)

    def stage_rates(self) -> dict[str, float]:
        present = {k for s in self.seeds.values() for k in s.stage_counts}
        names = [k for k in STAGE_RATE_ORDER if k in present]
        return {k: sum(s.stage_counts.get(k, 0.0) for s in self.seeds.values()) / self.episodes for k in names}

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.ci95
        return {"method": self.method, "task": self.task, "demos": self.demos, "episodes": self.episodes,
                "pc_success": round(self.pc_success, 2), "ci95": [round(lo, 2), round(hi, 2)],
                "seeds": sorted(self.seeds), "spread": [round(v, 2) for v in self.spread],
                "stage_rates": {k: round(v, 4) for k, v in self.stage_rates().items()},
                "paper_pc_success": paper_success(self.method, self.task, self.demos)}


def _run_info(run: Path) -> dict[str, Any] | None:
    """The first level's run.json of a run folder (low level first: every method has one)."""
    if not run.is_dir():
        return None
    for level in ("low", "high", *sorted(p.name for p in run.iterdir() if p.is_dir())):
        path = run / level / "run.json"
        if path.is_file():
            return json.loads(path.read_text())
    return None


def read_cells(root: str | Path) -> tuple[list[Cell], list[str]]:
    """Every evaluation under ``root`` as cells (sorted), and a note for each file that could not be placed."""
    root = Path(root)
    if not root.is_dir():
        raise DexcraftError(f"{root}: no such experiments folder")
    cells: dict[tuple[str, str, int], Cell] = {}
    skipped: list[str] = []
    for path in sorted(root.rglob("eval_info.json")):
        try:
            info = json.loads(path.read_text())
            episodes = info["per_episode"]
            task = info["task"]
        except (OSError, ValueError, KeyError, TypeError) as err:
            skipped.append(f"{path}: not an evaluation ({type(err).__name__})")
            continue
        method = "oracle" if info.get("oracle") else info.get("method", "hp_scratch")
        # the run folder as recorded, else the folder around the evaluation (trees copied elsewhere)
        run = Path(info.get("run", ""))
        run_info = _run_info(run) if run.is_dir() else None
        if run_info is None:
            run_info = _run_info(path.parent.parent)
        if run_info is None or "num_demos" not in run_info:
            skipped.append(f"{path}: its run's run.json (with num_demos) was not found")
            continue
        demos = int(run_info["num_demos"])
        seed = int(run_info.get("train_config", {}).get("seed", 0))
        cell = cells.setdefault((method, task, demos), Cell(method, task, demos))
        result = cell.seeds.setdefault(seed, SeedResult(seed))
        result.episodes += len(episodes)
        result.successes += sum(bool(e.get("success")) for e in episodes)
        for name in STAGE_RATE_ORDER:
            reached = [e["stages"][name] for e in episodes if isinstance(e.get("stages"), dict) and
                       name in e["stages"]]
            if reached:
                result.stage_counts[name] = result.stage_counts.get(name, 0.0) + sum(map(bool, reached))
    return sorted(cells.values(), key=lambda c: (c.method, c.task, c.demos)), skipped
