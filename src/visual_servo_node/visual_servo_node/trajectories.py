"""Target trajectories in the image (ROS-free): the IBVS paper's tracking tasks.

Each returns the desired image position [px] at time t [s] since the start: ``step`` (a jump
by ``size`` along x), ``square`` (the perimeter of a ``size``-pixel square at constant speed),
``circle`` (radius ``size``/2) and ``sinusoid`` (x sweeps ``size`` linearly, y oscillates with
amplitude ``size``/4), one lap per ``period``.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['SHAPES', 'target_at']

SHAPES = ('step', 'square', 'circle', 'sinusoid')


def target_at(shape: str, t: float, centre: tuple[float, float], size: float,
              period: float) -> np.ndarray:
    cx, cy = centre
    s = (t / period) % 1.0
    if shape == 'step':
        return np.array([cx + size, cy])
    if shape == 'circle':
        a = 2 * math.pi * s
        return np.array([cx + 0.5 * size * math.cos(a), cy + 0.5 * size * math.sin(a)])
    if shape == 'square':
        half = 0.5 * size
        corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half],
                            [-half, -half]])
        k = min(int(s * 4), 3)
        f = s * 4 - k
        p = corners[k] + f * (corners[k + 1] - corners[k])
        return np.array([cx + p[0], cy + p[1]])
    if shape == 'sinusoid':
        tri = 2 * s if s < 0.5 else 2 - 2 * s          # there and back along x
        return np.array([cx + size * (tri - 0.5), cy + 0.25 * size * math.sin(4 * math.pi * s)])
    raise ValueError(f'unknown trajectory shape {shape!r} (one of {", ".join(SHAPES)})')
