"""Joint limits typed in from reference/robot_assets.md, independently of the package's parameter tables."""

import math

LEAP_LIMITS = {
    "0": (-1.047, 1.047), "4": (-1.047, 1.047), "8": (-1.047, 1.047),
    "1": (-0.314, 2.23), "5": (-0.314, 2.23), "9": (-0.314, 2.23),
    "2": (-0.506, 1.885), "6": (-0.506, 1.885), "10": (-0.506, 1.885),
    "3": (-0.366, 2.042), "7": (-0.366, 2.042), "11": (-0.366, 2.042),
    "12": (-0.349, 2.094), "13": (-0.47, 2.443), "14": (-1.20, 1.90), "15": (-1.34, 1.88),
}  # fmt: skip
XARM6_LIMITS = {
    "joint1": (-2 * math.pi, 2 * math.pi), "joint2": (-2.059, 2.0944), "joint3": (-3.927, 0.19198),
    "joint4": (-2 * math.pi, 2 * math.pi), "joint5": (-1.69297, math.pi), "joint6": (-2 * math.pi, 2 * math.pi),
}  # fmt: skip
_FINGER = {"J4": (-0.349066, 0.349066), "J3": (-0.261799, 1.5708), "J2": (0.0, 1.5708), "J1": (0.0, 1.5708)}
SHADOW_LIMITS = {f"{f}{j}": lim for f in ("FF", "MF", "RF", "LF") for j, lim in _FINGER.items()}
SHADOW_LIMITS.update({
    "LFJ5": (0.0, 0.785398), "THJ5": (-1.0472, 1.0472), "THJ4": (0.0, 1.22173), "THJ3": (-0.20944, 0.20944),
    "THJ2": (-0.698132, 0.698132), "THJ1": (-0.261799, 1.5708),
})
