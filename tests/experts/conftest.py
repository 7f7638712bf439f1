"""Expert tests build their tools' URDFs in a folder of this test session, not in the user's cache."""

from __future__ import annotations

from collections.abc import Iterator

import pytest


@pytest.fixture(autouse=True)
def _private_urdf_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DEXCRAFT_PB_CACHE", str(tmp_path_factory.getbasetemp() / "urdf"))
        yield
