"""The graspxl-style source: valid trajectories of its power grasp types only, approach directions more spread
than the synth source's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from dexcraft_pb.pretrain import graspxl_style
from dexcraft_pb.pretrain.generator import GenerateConfig, generate
from dexcraft_pb.pretrain.grasp_types import grasp_type
from dexcraft_pb.pretrain.objects import ProceduralObject, sample_params
from dexcraft_pb.pretrain.reader import PretrainDataset
from dexcraft_pb.pretrain.synth import SynthConfig, synthesize_grasps
from learning.cli.main import main


def test_generates_valid_trajectories_of_its_power_types_only(tmp_path: Path, capsys):
    out = tmp_path / "gxs"
    assert main(["pretrain-data", "generate", "--source", "graspxl-style", "--num", "3", "--out", str(out),
                 "--seed", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["num_trajectories"] == 3
    meta = json.loads((out / "pretrain.json").read_text())
    assert meta["generation"]["source"] == "graspxl-style" and meta["num_trajectories"] == 3
    data = PretrainDataset(out, pointcloud=False)
    allowed = {grasp_type(name).id for name in graspxl_style.POWER_TYPES}
    for i in range(3):
        td, info = data.stored(i), data.info(i)
        assert info["grasp_type"] in graspxl_style.POWER_TYPES and set(td["grasp_type"].tolist()) <= allowed
        assert bool(td["success"][-1]) and td["action"].shape[1] == 28 and td["stage"][-1] == 2
    rows = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert {row["grasp_type"] for row in rows} <= set(graspxl_style.POWER_TYPES)


def test_approach_directions_spread_wider_than_synth():
    """On one box, one 16-candidate batch per power type: the mean angle between a grasp's approach direction
    and the nearest face normal (0-54.7 degrees) is larger for graspxl-style than for synth."""
    torch.set_num_threads(1)
    obj = ProceduralObject("box", sample_params("box", np.random.default_rng(1)), 0.07)
    angles = {}
    for name, cone in (("synth", 0.0), ("graspxl-style", graspxl_style.APPROACH_CONE)):
        records = []
        for gtype in graspxl_style.POWER_TYPES[:2]:
            records += synthesize_grasps(obj, gtype, 16, np.random.default_rng(3),
                                         SynthConfig(batch_size=16, max_rounds=1, approach_cone=cone))
        assert len(records) >= 6
        angles[name] = graspxl_style.face_normal_angles(graspxl_style.approach_directions(records))
    assert angles["graspxl-style"].mean() > angles["synth"].mean() + 8.0, {k: v.mean() for k, v in angles.items()}


def test_source_takes_no_path(tmp_path: Path):
    from dexcraft_pb.pretrain.folder import GenerationError

    with pytest.raises(GenerationError, match="graspxl-style takes no path"):
        generate(GenerateConfig(source="graspxl-style", source_path=tmp_path, num=1, out=tmp_path / "o"),
                 progress=False)
