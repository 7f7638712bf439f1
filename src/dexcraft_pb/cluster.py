"""Connecting to a Ray cluster (the optional ``cluster`` extra) for every ``--ray ADDRESS`` option."""

from __future__ import annotations

from typing import Any

from dexcraft_pb.errors import DexcraftError


def ray_module(address: str) -> Any:
    """``ray``, connected to ``address`` (``auto``: the cluster ``ray start`` runs here; a running session is
    reused), or one clear error when ray is missing or no cluster answers."""
    try:
        import ray
    except ImportError:
        raise DexcraftError("--ray needs the optional 'cluster' extra (pip install -e .[cluster]); run without "
                            "--ray for local worker processes") from None
    if not ray.is_initialized():
        try:
            ray.init(address=address, log_to_driver=True)
        except (ConnectionError, ValueError, RuntimeError) as err:
            raise DexcraftError(f"--ray {address}: no Ray cluster to connect to ({str(err).splitlines()[0]}); "
                                "start one with `ray start --head`") from None
    return ray
