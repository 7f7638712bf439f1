"""The report's tables and plots: Table 1 (success per method, task and budget, beside the paper's), the
stage rates (Table 2's layout), success-vs-demos plots, as markdown, CSV, JSON and PNG.

A missing cell is shown as missing ("–"), never as zero; an average over the six tasks is shown only where all
six cells exist.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from statistics import mean
from typing import Any

from dexcraft_pb.io import write_atomic
from dexcraft_pb.registration import TASK_NAMES
from learning.report.cells import STAGE_RATE_ORDER, Cell
from learning.report.paper import BUDGETS, PAPER_AVERAGE, PAPER_ROWS, paper_success

MISSING = "–"


def _methods(cells: list[Cell]) -> list[str]:
    present = {c.method for c in cells}
    return [m for m in PAPER_ROWS if m in present] + sorted(present - set(PAPER_ROWS))


def _budgets(cells: list[Cell]) -> list[int]:
    return sorted(set(BUDGETS) | {c.demos for c in cells})


def averages(cells: list[Cell]) -> list[dict[str, Any]]:
    """Per method and budget: the mean success over the six tasks, where all six cells exist."""
    by_key = {(c.method, c.task, c.demos): c for c in cells}
    out = []
    for method in _methods(cells):
        for demos in _budgets(cells):
            row = [by_key.get((method, task, demos)) for task in TASK_NAMES]
            if all(row):
                paper = PAPER_AVERAGE.get(method)
                out.append({"method": method, "demos": demos, "pc_success": round(mean(c.pc_success for c in row), 2),
                            "paper_pc_success": paper[BUDGETS.index(demos)] if paper and demos in BUDGETS else None})
    return out


def _cell_text(cell: Cell | None, paper: float | None) -> str:
    if cell is None:
        return MISSING if paper is None else f"{MISSING} [{paper:g}]"
    lo, hi = cell.ci95
    seeds = f" ±{(cell.spread[1] - cell.spread[0]) / 2:.1f} ({len(cell.seeds)} seeds)" if len(cell.seeds) > 1 else ""
    text = f"{cell.pc_success:.1f}{seeds} ({lo:.0f}–{hi:.0f})"
    return text if paper is None else f"{text} [{paper:g}]"


def table1_markdown(cells: list[Cell]) -> str:
    by_key = {(c.method, c.task, c.demos): c for c in cells}
    budgets = _budgets(cells)
    avg = {(a["method"], a["demos"]): a for a in averages(cells)}
    header = ["method"] + [f"{t} {d}" for t in TASK_NAMES for d in budgets] + [f"avg {d}" for d in budgets]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for method in _methods(cells):
        row = [PAPER_ROWS.get(method, method)]
        row += [_cell_text(by_key.get((method, t, d)), paper_success(method, t, d))
                for t in TASK_NAMES for d in budgets]
        for d in budgets:
            paper_avg = PAPER_AVERAGE.get(method)
            paper = paper_avg[BUDGETS.index(d)] if paper_avg and d in BUDGETS else None
            a = avg.get((method, d))
            value = MISSING if a is None else f"{a['pc_success']:.1f}"
            row.append(value if paper is None else f"{value} [{paper:g}]")
        lines.append("| " + " | ".join(row) + " |")
    notes = ("Success (%) with the Wilson 95% interval of the pooled episodes in parentheses and the paper's number "
             "in brackets; several training seeds show their mean ± half the spread. – : not measured.")
    return "\n".join([*lines, "", notes]) + "\n"


def stages_markdown(cells: list[Cell]) -> str:
    present = [n for n in STAGE_RATE_ORDER if any(n in c.stage_rates() for c in cells)]
    header = ["method", "task", "demos", "episodes", *present]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for c in sorted(cells, key=lambda c: (_methods(cells).index(c.method), TASK_NAMES.index(c.task)
                                          if c.task in TASK_NAMES else 99, c.demos)):
        rates = c.stage_rates()
        lines.append("| " + " | ".join([PAPER_ROWS.get(c.method, c.method), c.task, str(c.demos), str(c.episodes),
                                        *(f"{100 * rates[n]:.1f}" if n in rates else MISSING for n in present)]) + " |")
    return "\n".join(lines) + "\n"


def cells_csv(cells: list[Cell]) -> str:
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(["method", "task", "demos", "episodes", "pc_success", "ci95_low", "ci95_high", "seeds",
                     "spread_low", "spread_high", "paper_pc_success", *STAGE_RATE_ORDER])
    for c in cells:
        d = c.to_dict()
        rates = d["stage_rates"]
        writer.writerow([c.method, c.task, c.demos, c.episodes, d["pc_success"], *d["ci95"],
                         " ".join(map(str, d["seeds"])), *d["spread"],
                         "" if d["paper_pc_success"] is None else d["paper_pc_success"],
                         *(rates.get(n, "") for n in STAGE_RATE_ORDER)])
    return out.getvalue()


def plot_success(cells: list[Cell], out_dir: Path) -> list[Path]:
    """One success-vs-demos PNG per task with cells, and one of the six-task average (intervals as bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for task in [t for t in TASK_NAMES if any(c.task == t for c in cells)] + ["average"]:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        drawn = False
        for method in _methods(cells):
            if task == "average":
                points = [(a["demos"], a["pc_success"], 0.0, 0.0) for a in averages(cells) if a["method"] == method]
            else:
                points = [(c.demos, c.pc_success, c.pc_success - c.ci95[0], c.ci95[1] - c.pc_success)
                          for c in cells if c.method == method and c.task == task]
            if not points:
                continue
            points.sort()
            xs, ys, lo, hi = zip(*points, strict=True)
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=PAPER_ROWS.get(method, method))
            drawn = True
        if not drawn:
            plt.close(fig)
            continue
        ax.set_xlabel("demonstrations")
        ax.set_ylabel("success (%)")
        ax.set_ylim(0, 100)
        ax.set_title(task.replace("_", " "))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / f"success_{task}.png"
        tmp = path.with_name(f".{path.stem}.tmp.png")
        fig.savefig(tmp, dpi=100)
        plt.close(fig)
        tmp.replace(path)
        written.append(path)
    return written


def write_report(cells: list[Cell], skipped: list[str], out_dir: str | Path) -> dict[str, Any]:
    """Write table1.md/.csv, stages.md, report.json and the plots into ``out_dir``; returns the JSON object."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "table1.md", "# Table 1: success rate (%)\n\n" + table1_markdown(cells))
    write_atomic(out_dir / "table1.csv", cells_csv(cells))
    write_atomic(out_dir / "stages.md", "# Stage rates (%)\n\n" + stages_markdown(cells))
    plots = plot_success(cells, out_dir)
    report = {"cells": [c.to_dict() for c in cells], "averages": averages(cells), "skipped": skipped,
              "files": sorted(p.name for p in out_dir.iterdir() if not p.name.startswith("."))}
    report["files"] = sorted(set(report["files"]) | {p.name for p in plots} | {"report.json"})
    write_atomic(out_dir / "report.json", json.dumps(report, indent=2) + "\n")
    return report
