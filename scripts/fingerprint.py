"""Fingerprint a small seeded run of the whole pipeline, to check that a change keeps behaviour.

Runs, through the ``dexcraft`` command, on one task: expert demo collection, MimicGen, a few steps of each
training level and a short evaluation; prints one JSON object with a sha256 of every dataset array file, the
loss after the last step of each level (and a hash of its loss curve), and every evaluation episode's result.
Run it on two commits and compare the objects (``--compare OLD.json`` does it and exits 1 on a difference):

    python scripts/fingerprint.py --out /tmp/fp_new > new.json
    python scripts/fingerprint.py --out /tmp/fp_new --compare old.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

# Fields of a json file that depend on when or where a run happened, not on what it computed.
VOLATILE = {"wall_time_s", "steps_per_s", "samples_per_s", "created", "time", "elapsed_s", "duration_s",
            "episodes_per_min", "wall_s", "eval_s", "eval_ep_s", "resumed_episodes", "path", "eval_info", "demos",
            "sources", "run", "out", "seconds", "source_dataset", "generation_cpu_s"}


def _run(*args: str) -> str:
    env = dict(os.environ, RL_WARNINGS="0", PYTHONHASHSEED="0", OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "learning.cli.main", *args], capture_output=True, text=True,
                          env=env)
    if proc.returncode != 0:
        raise SystemExit(f"dexcraft {' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""


def _strip(value: object) -> object:
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def dataset_hashes(folder: Path) -> dict[str, str]:
    """sha256 of every array file (json files: their content without volatile fields)."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.name.startswith("."):
            continue
        rel = str(path.relative_to(folder))
        if path.suffix == ".json":
            data = json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode()
        else:
            data = path.read_bytes()
        out[rel] = hashlib.sha256(data).hexdigest()[:16]
    return out


def fingerprint(out: Path, task: str, steps: int) -> dict[str, object]:
    out.mkdir(parents=True, exist_ok=True)
    src, aug, run = out / "sources", out / "mimicgen", out / "run"
    _run("demos", "collect", "--task", task, "--num", "2", "--source", "expert", "--out", str(src), "--seed", "0",
         "--json")
    _run("demos", "augment", "--task", task, "--sources", str(src), "--num", "2", "--out", str(aug), "--json")
    result: dict[str, object] = {"task": task, "source_demos": dataset_hashes(src),
                              "mimicgen_demos": dataset_hashes(aug)}
    for level in ("low", "high"):
        summary = json.loads(_run("train", level, "--task", task, "--demos", str(aug), "--out", str(run / level),
                                  "--steps", str(steps), "--seed", "0", "--threads", "1", "--json"))
        curve = (run / level / "loss.csv").read_text()
        result[level] = {"final_loss": summary["final_loss"],
                         "loss_csv": hashlib.sha256(curve.encode()).hexdigest()[:16]}
    _run("eval", "--run", str(run), "--task", task, "--episodes", "3", "--workers", "1", "--batch-envs", "1",
         "--max-steps", "40", "--videos", "0", "--seed", "100000", "--json")
    info = json.loads((run / f"eval_{task}" / "eval_info.json").read_text())
    result["eval"] = _strip({"aggregated": info["aggregated"], "per_episode": info["per_episode"]})
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="scratch folder (must not exist yet or be a past --out)")
    parser.add_argument("--task", default="pliers")
    parser.add_argument("--steps", type=int, default=30, help="training steps per level (default: %(default)s)")
    parser.add_argument("--compare", help="a fingerprint JSON to compare with; exit 1 on any difference")
    args = parser.parse_args()
    result = fingerprint(Path(args.out), args.task, args.steps)
    print(json.dumps(result, sort_keys=True))
    if args.compare:
        old = _strip(json.loads(Path(args.compare).read_text()))
        result = _strip(result)
        diffs = [k for k in sorted(set(old) | set(result)) if old.get(k) != result.get(k)]
        if diffs:
            print(f"differs in: {', '.join(diffs)}", file=sys.stderr)
            return 1
        print("identical", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
