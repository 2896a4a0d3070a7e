"""Preallocated replay buffer that keeps ``terminated`` and ``truncated`` apart (pure numpy).

Only ``terminated`` stops bootstrapping; a truncated transition (time limit, observation timeout)
stores its real next observation and is bootstrapped through (SB3's timeout handling).
"""
import numpy as np
import torch


class ReplayBuffer:
    """Ring buffer of (obs, action, reward, next_obs, terminated, truncated), float32 arrays."""

    FIELDS = ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')

    def __init__(self, capacity, obs_dim, act_dim, rng: np.random.Generator):
        """Allocate ``capacity`` rows; ``rng`` draws the sample indices."""
        self.capacity = int(capacity)
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.rng = rng
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, act_dim), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.truncated = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        """Rows filled."""
        self.pos = 0
        """Next row to write."""

    def __len__(self):
        """Rows filled."""
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, truncated):
        """Store one transition (copied)."""
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = 1.0 if terminated else 0.0
        self.truncated[i] = 1.0 if truncated else 0.0
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size):
        """(obs, action, reward, next_obs, terminated) torch tensors of ``batch_size`` rows."""
        idx = self.rng.integers(0, self.size, size=batch_size)
        return (torch.from_numpy(self.obs[idx]), torch.from_numpy(self.action[idx]),
                torch.from_numpy(self.reward[idx]), torch.from_numpy(self.next_obs[idx]),
                torch.from_numpy(self.terminated[idx]))

    def obs_mean(self):
        """Mean observation over the stored transitions (obs_dim,) float64; zeros if empty."""
        if self.size == 0:
            return np.zeros(self.obs_dim)
        return self.obs[:self.size].mean(axis=0, dtype=np.float64)

    def state_dict(self):
        """Return the filled part as torch tensors (for checkpoints) plus counters."""
        n = self.size
        out = {name: torch.from_numpy(np.ascontiguousarray(getattr(self, name)[:n]))
               for name in self.FIELDS}
        out['pos'] = self.pos
        out['size'] = n
        return out

    def load_state_dict(self, state):
        """Restore from :meth:`state_dict`; refuses shapes that do not fit."""
        n = int(state['size'])
        if n > self.capacity:
            raise ValueError(f'replay state holds {n} rows, capacity is {self.capacity}')
        for name in self.FIELDS:
            arr = state[name].numpy()
            dst = getattr(self, name)
            if arr.shape[1:] != dst.shape[1:] or arr.shape[0] != n:
                raise ValueError(f'replay field {name}: shape {tuple(arr.shape)} does not fit '
                                 f'{(n,) + dst.shape[1:]}')
            dst[:n] = arr
        self.size = n
        self.pos = int(state['pos']) % self.capacity
