"""Videos of rendered episodes: frames from ``render`` written as looping GIFs."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_gif(frames: list[np.ndarray], path: Path, fps: int = 10) -> Path:
    """Write (H, W, 3) uint8 frames as a looping GIF atomically (temporary name, then rename)."""
    import imageio.v3 as iio

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.gif")
    iio.imwrite(tmp, np.stack(frames), duration=int(1000 / fps), loop=0)
    tmp.replace(path)
    return path
