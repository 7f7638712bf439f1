"""dexcraft_pb: the simulation side of dexcraft-pb (robots, tools, tasks, experts, demos, pretraining data).

It knows nothing about learning; the ``learning`` package builds on it.
"""

from pathlib import Path

__version__ = "0.1.0"

PACKAGE_ROOT = Path(__file__).resolve().parent


def urdf_dir() -> Path:
    """The folder that holds the generated robot URDFs (``urdf/`` in a source checkout)."""
    here = PACKAGE_ROOT.parent.parent / "urdf"
    if here.is_dir():
        return here
    return PACKAGE_ROOT / "_urdf"


# Last, as it imports the package: loads PyBullet without its build banner on stderr (see dexcraft_pb.sim).
import dexcraft_pb.sim  # noqa: E402, F401
