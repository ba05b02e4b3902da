"""Anderson acceleration of a fixed-point iteration (the network's hematocrits)."""

from __future__ import annotations

import numpy as np


class Anderson:
    """Anderson acceleration of x <- x + w f(x) (type II, least squares over the last
    ``depth`` differences): x_new = x + w f - (dX + w dF) gamma, gamma minimising
    ||f - dF gamma||_2.  Depth 0 is plain relaxation."""

    def __init__(self, depth: int):
        self.depth = depth
        self.reset()

    def reset(self):
        self.x, self.f, self.dX, self.dF = None, None, [], []

    def step(self, x: np.ndarray, f: np.ndarray, w: float) -> np.ndarray:
        if self.x is not None and self.depth:
            self.dX.append(x - self.x)
            self.dF.append(f - self.f)
            self.dX, self.dF = self.dX[-self.depth:], self.dF[-self.depth:]
        self.x, self.f = x.copy(), f.copy()
        if not self.dF:
            return x + w * f
        dF, dX = np.stack(self.dF), np.stack(self.dX)  # (k, m): dF.T is column-major
        gamma = np.linalg.lstsq(dF.T, f, rcond=None)[0]
        return x + w * f - gamma @ (dX + w * dF)
