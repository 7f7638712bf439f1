#!/usr/bin/env python
"""Regenerate urdf/*.urdf from the parameter tables in dexcraft_pb.robots (run after changing a table)."""

from __future__ import annotations

import argparse
from pathlib import Path

from dexcraft_pb.robots.urdf_gen import write_all


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "urdf",
                        help="output folder (default: the repository's urdf/)")
    args = parser.parse_args()
    for path in write_all(args.out):
        print(path)


if __name__ == "__main__":
    main()
