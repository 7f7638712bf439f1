"""``pretrain-data generate --type-weights``: grasp types cycled (uniform) or drawn with Table 10's counts."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from dexcraft_pb.pretrain.folder import GenerationError
from dexcraft_pb.pretrain.generator import GenerateConfig, _identity, generate
from dexcraft_pb.pretrain.grasp_types import g2d_pretrain_types
from dexcraft_pb.pretrain.tasks import task_type


def test_uniform_cycles_and_paper_follows_table_10() -> None:
    types = g2d_pretrain_types()
    assert [task_type(0, t, "uniform") for t in range(31)] == [gt.name for gt in types]
    n = 20000
    drawn = Counter(task_type(0, t, "paper") for t in range(n))
    total = sum(gt.g2d_pretrain_trajectories for gt in types)
    for gt in types:
        expected = gt.g2d_pretrain_trajectories / total
        assert abs(drawn[gt.name] / n - expected) < 4 * (expected * (1 - expected) / n) ** 0.5 + 1e-3, gt.name
    assert drawn["1_Large_Diameter"] > 20 * drawn["27_Quadpod"]  # 37003 vs 423 in the paper
    assert [task_type(3, t, "paper") for t in range(50)] == [task_type(3, t, "paper") for t in range(50)]
    assert [task_type(3, t, "paper") for t in range(50)] != [task_type(4, t, "paper") for t in range(50)]


def test_uniform_folders_keep_their_settings_and_bad_weights_fail(tmp_path: Path) -> None:
    uniform = GenerateConfig(source="synth", num=1, out=tmp_path / "a")
    assert "type_weights" not in _identity(uniform, None, ())  # folders made before the option still resume
    paper = GenerateConfig(source="synth", num=1, out=tmp_path / "b", type_weights="paper")
    assert _identity(paper, None, ())["type_weights"] == "paper"
    with pytest.raises(GenerationError, match="applies to --source synth"):
        generate(GenerateConfig(source="dexonomy", source_path=tmp_path, num=1, out=tmp_path / "c",
                                type_weights="paper"), progress=False)
    with pytest.raises(GenerationError, match="unknown --type-weights"):
        generate(GenerateConfig(source="synth", num=1, out=tmp_path / "d", type_weights="nope"), progress=False)
    assert not any((tmp_path / name).exists() for name in "cd")
