"""Text-blind baselines every reader asks for: the object stays still, and the mean training trajectory.

Both predict (T, 6) trajectories ``[x, y, z, r0, r1, r2]`` in first-frame camera coordinates from the
initial position alone (rotation form as the tokenizer's: rpy or rotvec).
"""

from __future__ import annotations

import numpy as np


class StillBaseline:
    """The object stays where it starts, unrotated."""

    name = "still"

    def fit(self, trajectories) -> StillBaseline:
        """Nothing to fit."""
        return self

    def predict(self, initial_position: np.ndarray, length: int) -> np.ndarray:
        """The object stays at ``initial_position`` with zero rotation for ``length`` steps."""
        out = np.zeros((length, 6))
        out[:, :3] = initial_position
        return out


class MeanTrajectoryBaseline:
    """The mean training displacement (relative to the initial position) and rotation per step.

    Trajectories shorter than the longest are padded with their last pose before averaging.
    """

    name = "mean_training_trajectory"

    def __init__(self):
        self.mean: np.ndarray | None = None

    def fit(self, trajectories) -> MeanTrajectoryBaseline:
        """The mean trajectory relative to its start over ``trajectories`` ((T_i, 6) each)."""
        trajs = [np.asarray(t, float) for t in trajectories]
        if not trajs:
            raise ValueError("MeanTrajectoryBaseline.fit needs at least one trajectory")
        L = max(len(t) for t in trajs)
        rel = []
        for t in trajs:
            t = np.concatenate([t, np.repeat(t[-1:], L - len(t), axis=0)])
            r = t.copy()
            r[:, :3] -= t[0, :3]
            rel.append(r)
        self.mean = np.mean(rel, axis=0)
        return self

    def predict(self, initial_position: np.ndarray, length: int) -> np.ndarray:
        """The mean trajectory from ``initial_position``, padded or cut to ``length`` steps."""
        if self.mean is None:
            raise RuntimeError("call fit() first")
        m = self.mean
        m = np.concatenate([m, np.repeat(m[-1:], max(0, length - len(m)), axis=0)])[:length].copy()
        m[:, :3] += initial_position
        return m
