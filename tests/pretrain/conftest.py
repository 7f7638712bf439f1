"""Fixtures for the pretraining-data tests: a tiny Dexonomy-format dataset and an object-file cache."""

from __future__ import annotations

from pathlib import Path

import pytest

from dexcraft_pb.pretrain.dexonomy_fixture import write_dexonomy_fixture


@pytest.fixture(scope="session")
def dexonomy_v2(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """(dataset root, grasp files) in the current Dexonomy layout; shared, so tests must not modify it."""
    root = tmp_path_factory.mktemp("dexonomy_v2")
    return root, write_dexonomy_fixture(root, n=6, seed=0)


@pytest.fixture(scope="session")
def dexonomy_v1(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """(dataset root, grasp files) in the legacy v1 layout."""
    root = tmp_path_factory.mktemp("dexonomy_v1")
    return root, write_dexonomy_fixture(root, n=3, seed=1, version=1)


@pytest.fixture(scope="session")
def object_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where object URDF/OBJ files go during the tests (never the shared default cache)."""
    return tmp_path_factory.mktemp("object_cache")
