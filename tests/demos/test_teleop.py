from __future__ import annotations

import numpy as np
import pybullet

from dexcraft_pb.demos.teleop import KEYMAP_TEXT, TeleopKeys, TeleopSession

DOWN, TRIGGERED = pybullet.KEY_IS_DOWN, pybullet.KEY_WAS_TRIGGERED


def events(*keys: str, state: int = DOWN) -> dict[int, int]:
    return {ord(k): state for k in keys}


def test_arm_keys_map_to_world_axes_and_rotations():
    keys = TeleopKeys()
    a = keys.action(events("w", "q", "u"))
    assert a[0] == keys.translation and a[2] == keys.translation and a[5] == keys.rotation
    assert np.count_nonzero(a) == 3
    b = keys.action(events("s", "d", "e", "k", "l", "o"))
    np.testing.assert_allclose(b[:6], [-keys.translation] * 3 + [-keys.rotation] * 3)
    assert not keys.action(events("w", "s")).any()  # opposite keys cancel


def test_finger_primitives_and_thumb_joints():
    keys = TeleopKeys()
    bend_index = keys.action(events("z"))
    assert set(np.nonzero(bend_index)[0] - 6) == {0, 8, 12} and bend_index[6] > 0
    straighten_ring = keys.action(events("n"))
    assert set(np.nonzero(straighten_ring)[0] - 6) == {2, 10, 14} and straighten_ring[8] < 0
    thumb = keys.action(events("5", "8", "9", "="))
    assert thumb[6 + 3] > 0 and thumb[6 + 7] < 0 and thumb[6 + 11] > 0 and thumb[6 + 15] < 0


def test_session_start_save_discard():
    session = TeleopSession()
    _, cmds = session.handle(events("r", state=TRIGGERED | DOWN))
    assert cmds == ["start"] and session.recording
    _, cmds = session.handle(events("r"))  # held, not pressed again: no new command
    assert cmds == [] and session.recording
    _, cmds = session.handle(events("p", state=TRIGGERED))
    assert cmds == ["save"] and not session.recording
    session.handle(events("r", state=TRIGGERED))
    _, cmds = session.handle(events("g", state=TRIGGERED))
    assert cmds == ["discard"] and not session.recording


def test_keymap_text_lists_every_key():
    for key in ["w", "s", "a", "d", "q", "e", "i", "k", "j", "l", "u", "o", "z", "x", "c", "v", "b", "n",
                "5/6", "7/8", "9/0", "-/=", "r ", "p ", "g "]:
        assert key in KEYMAP_TEXT
