"""Keyboard teleoperation in the PyBullet GUI (``dexcraft demos teleop``).

The input layer (``TeleopKeys``, ``TeleopSession``) turns a PyBullet keyboard-event dict into a 22-D action and
session commands; it needs no display, so tests drive it with scripted key events. ``run_teleop`` wires it to
a GUI window and a dataset writer.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet

from dexcraft_pb.demos.dataset import DemoWriter, Trajectory
from dexcraft_pb.errors import DexcraftError

# key -> (action index, direction). Arm: translation along world axes and roll/pitch/yaw about them.
ARM_KEYS: dict[str, tuple[int, float]] = {
    "w": (0, +1), "s": (0, -1), "a": (1, +1), "d": (1, -1), "q": (2, +1), "e": (2, -1),
    "i": (3, +1), "k": (3, -1), "j": (4, +1), "l": (4, -1), "u": (5, +1), "o": (5, -1),
}  # fmt: skip
# Finger primitives: (bend, straighten) keys -> LEAP action indices (paper order) they move together.
FINGER_KEYS: dict[tuple[str, str], tuple[int, ...]] = {
    ("z", "x"): (0, 8, 12),  # index: MCP flexion, PIP, DIP
    ("c", "v"): (1, 9, 13),  # middle
    ("b", "n"): (2, 10, 14),  # ring
    ("5", "6"): (3,),  # thumb CMC
    ("7", "8"): (7,),  # thumb axial
    ("9", "0"): (11,),  # thumb MCP
    ("-", "="): (15,),  # thumb IP
}
COMMAND_KEYS = {"r": "start", "p": "save", "g": "discard", "h": "help"}

KEYMAP_TEXT = """\
arm   w/s +x/-x   a/d +y/-y   q/e up/down   i/k roll   j/l pitch   u/o yaw   (world axes)
hand  z/x index bend/straighten   c/v middle   b/n ring
      5/6 thumb CMC   7/8 thumb axial   9/0 thumb MCP   -/= thumb IP
run   r (re)start the episode and record   p save episode   g discard episode   h print this map
      close the window to quit"""


@dataclass(frozen=True)
class TeleopKeys:
    """Step sizes per control step while a key is held: translation (m), rotation (rad), fingers (rad)."""

    translation: float = 0.005
    rotation: float = 0.03
    finger: float = 0.05

    def action(self, events: dict[int, int]) -> np.ndarray:
        """22-D action from PyBullet keyboard events {key code: state flags} (held or just pressed keys)."""
        held = {chr(code) for code, state in events.items()
                if code < 256 and state & (pybullet.KEY_IS_DOWN | pybullet.KEY_WAS_TRIGGERED)}
        action = np.zeros(22)
        for key, (index, sign) in ARM_KEYS.items():
            if key in held:
                action[index] += sign * (self.translation if index < 3 else self.rotation)
        for (bend, straighten), joints in FINGER_KEYS.items():
            direction = (bend in held) - (straighten in held)
            for joint in joints:
                action[6 + joint] += direction * self.finger
        return action


@dataclass
class TeleopSession:
    """Start / save / discard state machine over the key events; records while started."""

    keys: TeleopKeys = field(default_factory=TeleopKeys)
    recording: bool = False

    def commands(self, events: dict[int, int]) -> list[str]:
        """Session commands whose key was pressed in this batch of events (edges, not holds)."""
        pressed = {chr(c) for c, s in events.items() if c < 256 and s & pybullet.KEY_WAS_TRIGGERED}
        return [cmd for key, cmd in COMMAND_KEYS.items() if key in pressed]

    def handle(self, events: dict[int, int]) -> tuple[np.ndarray, list[str]]:
        """(action, commands) for one control step; starting switches recording on, save/discard off."""
        commands = self.commands(events)
        if "start" in commands:
            self.recording = True
        if "save" in commands or "discard" in commands:
            self.recording = False
        return self.keys.action(events), commands


def run_teleop(task: str, out: str | Path, seed: int = 0, max_episodes: int | None = None) -> dict[str, Any]:
    """Open the GUI and record episodes a person drives; saved episodes go to the dataset folder ``out``."""
    import os

    from dexcraft_pb.registration import make

    if not os.environ.get("DISPLAY"):
        raise DexcraftError("teleop opens the PyBullet window and needs a display (DISPLAY is not set)")
    writer = DemoWriter(out, {"task": task, "hand": "leap", "source": "teleop", "obs_mode": "pointcloud"})
    session = TeleopSession()
    env = make(task, obs_mode="pointcloud", gui=True, max_episode_steps=10**6)
    client = env.client
    saved = 0
    episode_seed = seed + len(writer)
    obs, info = env.reset(seed=episode_seed)
    trajectory = Trajectory(seed=episode_seed)
    print(KEYMAP_TEXT)
    try:
        while client.isConnected() and (max_episodes is None or saved < max_episodes):
            events = client.getKeyboardEvents()
            action, commands = session.handle(events)
            if "help" in commands:
                print(KEYMAP_TEXT)
            if "save" in commands and len(trajectory):
                writer.add(trajectory, {"success": bool(info["success"])})
                saved += 1
                print(f"saved episode {len(writer)} (success: {info['success']})")
            if "save" in commands or "discard" in commands:
                episode_seed += 1
            if "start" in commands or "save" in commands or "discard" in commands:
                # A recorded episode starts from its seed's reset state, so it replays exactly.
                obs, info = env.reset(seed=episode_seed)
                trajectory = Trajectory(seed=episode_seed)
                continue
            tool, goal = env.tool.pose().as_array(), env.goal.as_array()
            next_obs, _, _, _, info = env.step(action)
            if session.recording:
                trajectory.add(obs, action, info, tool, goal)
            obs = next_obs
    finally:
        env.close()
    return {"task": task, "saved": saved, "num_trajectories": len(writer), "out": str(out)}
