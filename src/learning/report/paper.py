"""The paper's Table 1 as data: success (%) per method, task and demonstration budget (500 episodes each).

Rows are keyed by this project's method names (DESIGN §9), so a measured cell can stand beside the paper's.
"""

from __future__ import annotations

from typing import Final

from dexcraft_pb.registration import TASK_NAMES

BUDGETS: Final[tuple[int, ...]] = (20, 50, 100)
# method -> the paper's row name
PAPER_ROWS: Final[dict[str, str]] = {"dp": "DP", "dp3": "DP3", "dp3_pt": "DP3-PT", "hp_graspxl": "GraspXL-PT",
                                     "hp_scratch": "HP-Scratch", "hp_pretrain": "Ours"}
# method -> 18 numbers: (20, 50, 100 demos) for each task in TASK_NAMES order (spray bottle ... pen)
_TABLE1: Final[dict[str, tuple[float, ...]]] = {
    "dp": (0.4, 0.4, 0.8, 2.0, 2.4, 3.8, 0.6, 0.8, 1.8, 0.4, 1.8, 2.2, 0.0, 1.6, 2.2, 2.8, 3.6, 3.2),
    "dp3": (2.4, 4.8, 21.0, 3.2, 8.0, 15.8, 1.8, 4.4, 14.2, 2.4, 7.6, 13.4, 2.4, 20.0, 39.2, 2.2, 5.6, 10.4),
    "dp3_pt": (7.6, 15.2, 29.0, 11.2, 26.6, 35.2, 11.4, 5.8, 17.4, 10.4, 21.2, 23.2, 10.4, 38.8, 43.8, 9.2, 25.8,
               29.6),
    "hp_graspxl": (16.8, 44.0, 44.2, 7.4, 34.6, 36.8, 3.2, 42.0, 58.8, 15.8, 32.6, 38.8, 21.0, 43.2, 71.6, 13.6,
                   31.4, 42.0),
    "hp_scratch": (43.6, 58.6, 57.0, 29.8, 27.8, 44.2, 43.8, 64.2, 73.8, 31.6, 50.0, 54.2, 34.2, 61.8, 70.8, 48.8,
                   31.0, 47.6),
    "hp_pretrain": (59.2, 61.4, 68.4, 33.2, 46.4, 45.4, 54.0, 72.8, 78.6, 32.8, 58.0, 62.6, 49.2, 66.6, 77.2, 43.8,
                    56.4, 54.6),
}
# the paper's average column (the mean of the six tasks, as printed)
PAPER_AVERAGE: Final[dict[str, tuple[float, float, float]]] = {
    "dp": (1.0, 1.8, 2.3), "dp3": (2.4, 8.4, 19.1), "dp3_pt": (10.1, 22.3, 29.7), "hp_graspxl": (13.0, 37.8, 48.7),
    "hp_scratch": (38.7, 48.9, 58.0), "hp_pretrain": (45.4, 60.3, 64.6),
}


def paper_success(method: str, task: str, demos: int) -> float | None:
    """The paper's Table 1 number for a cell, or None where the paper has none."""
    row = _TABLE1.get(method)
    if row is None or task not in TASK_NAMES or demos not in BUDGETS:
        return None
    return row[TASK_NAMES.index(task) * len(BUDGETS) + BUDGETS.index(demos)]
