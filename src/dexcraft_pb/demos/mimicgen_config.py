"""MimicGen settings (``MimicGenConfig``) and the named generation schemes a dataset is made with.

Two schemes have names (``--scheme``): "port", this port's defaults, and "paper", the plain MimicGen scheme
(``PAPER_CONFIG``); :mod:`~dexcraft_pb.demos.mimicgen` says what the port changes and why. Imports no simulator,
so the command line can list the schemes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class MimicGenConfig:
    """Attributes:
    interpolation_steps: steps to move from the current pose to the start of a transformed segment.
    end_offset: range of extra steps appended after each source subtask end.
    action_noise: std of Gaussian noise added to the arm part of every action (physical units).
    speed: TCP translation bound per step while tracking (m); rotation bound is ``rot_speed`` (rad).
    targets: "commanded" replays the source's commanded TCP targets (FK of its arm joint targets, as MimicGen
        replays controller targets); "measured" replays its measured TCP poses.
    source_per: "episode" draws one source demo for all subtasks, "subtask" one per subtask.
    goal_source: "episode" continues the goal-relative subtasks with the episode's source; "nearest_grasp"
        switches, after the lift, to the source whose tool sat in its hand most like the tool sits now (the
        trigger's finger motion then meets the tool where it met it in that source).
    nearest_sources: draw the episode's source among the k sources whose goal, seen from the tool's start pose,
        is nearest the new episode's (MimicGen's nearest-neighbour source selection); 0 draws among all.
    merge_same_frame: consecutive subtasks with the same reference frame and source run as one segment
        (no interpolation between them: the source motion continues as it was).
    in_hand: for goal-relative subtasks, correct the path for the tool's measured pose in the hand, so the tool
        (not the hand) follows the source's tool path relative to the goal.
    lift: split the first goal-relative segment where the source tool leaves its lift: the frames before (the
        hand closing and lifting, within ``lift_tolerance`` m horizontally and 10° of its grasp pose) repeat the
        source's hand motion from where the hand is, and the interpolation then joins the goal-relative path at
        its first frame that is no lower than the tool is (frames below it would drag the tool through the table
        to a goal-relative start next to the goal).
    trigger_extension: steps the final subtask goes on after its source ran out (the source ends the moment its
        trigger fired): the arm holds its last target and the fingers keep the source's last finger velocity,
        so a press that starts a little further from the trigger still gets there — the final subtask's end
        offset.
    abort_without_grasp: end an attempt early (as ``no_grasp``) when the grasp subtask ends without a grasp.
    """

    interpolation_steps: int = 50
    end_offset: tuple[int, int] = (5, 10)
    action_noise: float = 0.0005
    speed: float = 0.02
    rot_speed: float = 0.1
    targets: str = "commanded"
    source_per: str = "episode"
    nearest_sources: int = 2
    goal_source: str = "nearest_grasp"
    merge_same_frame: bool = True
    in_hand: bool = True
    lift: bool = True
    lift_tolerance: float = 0.01
    trigger_extension: int = 20
    abort_without_grasp: bool = True


PAPER_CONFIG = MimicGenConfig(targets="measured", source_per="subtask", merge_same_frame=False, in_hand=False,
                              lift=False, trigger_extension=0, abort_without_grasp=False, nearest_sources=0,
                              goal_source="episode")
PORT_CONFIG = MimicGenConfig()
# The generation schemes a dataset can be made with (``--scheme``), by name: this port's defaults and the plain
# MimicGen scheme. A config that is neither (Python callers only) is the scheme "custom".
SCHEME_NAMES = ("port", "paper")


def scheme_config(name: str) -> MimicGenConfig:
    """The config of scheme ``name`` (one of ``SCHEME_NAMES``)."""
    if name not in SCHEME_NAMES:
        raise ValueError(f"unknown MimicGen scheme {name!r}; schemes: {', '.join(SCHEME_NAMES)}")
    return PORT_CONFIG if name == "port" else PAPER_CONFIG


def _json_normal(config: dict[str, Any]) -> Any:
    return json.loads(json.dumps(config))


def scheme_of(config: MimicGenConfig | dict[str, Any]) -> str:
    """The scheme a config (or its ``asdict`` as a dataset's meta holds it) belongs to: the named scheme it equals
    up to ``interpolation_steps`` (a setting of its own on the command line), else "custom"."""
    stored = _json_normal(asdict(config) if isinstance(config, MimicGenConfig) else config)
    for name in SCHEME_NAMES:
        base = asdict(scheme_config(name))
        if _json_normal({**base, "interpolation_steps": stored.get("interpolation_steps")}) == stored:
            return name
    return "custom"
