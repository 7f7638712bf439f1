"""Demo datasets as (n_obs, horizon) windows, drawn by torchrl's ``SliceSampler`` from a replay buffer.

A window is ``horizon`` consecutive frames of one trajectory: its first ``n_obs`` frames are the observation,
its ``horizon`` actions the action chunk (as in Diffusion Policy; a policy then executes actions
``n_obs - 1 .. n_obs - 1 + n_action``). Each trajectory is padded before it goes into the buffer — the first
frame repeated ``n_obs - 1`` times in front, the last frame ``horizon - n_obs`` times behind with a zero
(hold) action, all flagged ``is_pad`` — so every real step is the current observation of some window,
the final (trigger) steps included.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.keys import ACTION, EPISODE, GOAL_HAND_KP, IS_PAD, LOW_OBS_KEYS, OBS, POLICY_STATE_KEYS, STAGE, STEP


def pad_trajectory(td: TensorDict, n_obs: int, horizon: int) -> TensorDict:
    """One trajectory [T] -> [n_obs - 1 + T + horizon - n_obs] with edge frames repeated and flagged."""
    length = td.batch_size[0]
    front = td[:1].expand(n_obs - 1).clone() if n_obs > 1 else td[:0]
    back = td[-1:].expand(max(horizon - n_obs, 0)).clone()
    if back.batch_size[0]:
        back[ACTION] = torch.zeros_like(back[ACTION])
    out = torch.cat([front, td, back], dim=0)
    is_pad = torch.zeros(out.batch_size[0], dtype=torch.bool)
    is_pad[: n_obs - 1] = True
    is_pad[n_obs - 1 + length:] = True
    out[IS_PAD] = is_pad
    out[STEP] = torch.arange(out.batch_size[0])  # contiguous index inside the padded trajectory
    return out


def state_vector(td: TensorDict) -> torch.Tensor:
    """(..., POLICY_STATE_DIM) robot state: the ``POLICY_STATE_KEYS`` concatenated."""
    return torch.cat([td[key].to(torch.float32) for key in POLICY_STATE_KEYS], dim=-1)


class DemoWindows:
    """A replay buffer of padded trajectories that samples (B, horizon) windows.

    Args:
        dataset: the demo dataset folder (validated).
        n_obs: observation steps per window.
        horizon: window length = action chunk length.
        batch_size: windows per batch.
        obs_keys: observation keys to keep (the rest of the stored keys are dropped to save memory).
    """

    def __init__(self, dataset: DemoDataset, n_obs: int = 2, horizon: int = 16, batch_size: int = 32,
                 obs_keys: tuple[str, ...] = LOW_OBS_KEYS) -> None:
        if horizon < n_obs:
            raise ValueError(f"horizon ({horizon}) must be at least n_obs ({n_obs})")
        self.n_obs, self.horizon, self.batch_size = n_obs, horizon, batch_size
        keep = (*obs_keys, ACTION, GOAL_HAND_KP, EPISODE, STEP, STAGE)
        trajectories = [pad_trajectory(td.select(*keep), n_obs, horizon) for td in dataset]
        data = torch.cat(trajectories, dim=0)
        self.data = data
        self.num_frames = data.batch_size[0]
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(self.num_frames),
            sampler=SliceSampler(slice_len=horizon, traj_key=EPISODE, strict_length=True, cache_values=True),
            batch_size=batch_size * horizon,
        )
        self.buffer.extend(data)
        self.obs_keys = obs_keys

    def sample(self) -> TensorDict:
        """A batch [B] with ``obs/<key>`` (B, n_obs, ...), ``action`` (B, H, Da), ``goal_hand_kp`` (B, K, 3)."""
        flat = self.buffer.sample()
        windows = flat.view(self.batch_size, self.horizon)
        obs = TensorDict({key: windows[key][:, : self.n_obs] for key in self.obs_keys},
                         batch_size=[self.batch_size])
        current = windows[:, self.n_obs - 1]
        return TensorDict({
            OBS: obs,
            ACTION: windows[ACTION].to(torch.float32),
            GOAL_HAND_KP: current[GOAL_HAND_KP].to(torch.float32),
            IS_PAD: windows[IS_PAD],
            STAGE: current[STAGE],
        }, batch_size=[self.batch_size])
