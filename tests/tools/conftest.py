"""Fixtures for the tool tests: a fresh client per test and a private URDF cache for the session."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.client import make_client


@pytest.fixture(autouse=True, scope="session")
def _urdf_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """Keep generated URDFs out of the user's cache folder."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DEXCRAFT_PB_CACHE", str(tmp_path_factory.mktemp("urdf")))
        yield


@pytest.fixture
def client() -> Iterator[BulletClient]:
    bullet = make_client()
    yield bullet
    bullet.disconnect()
