"""Depth from focus over the frame (ROS-free): topography, step heights, orientation.

``TopographySweep`` steps the working distance upwards through a range and measures the
sharpness of every window of a grid at each step (the paper moves one ROI window over the
sample and autofocuses in it; measuring all windows on the same frames gives the same
per-window peaks in one sweep). Each window's depth is the peak of a Lorentzian fit to its
sharpness samples around its best one. Depths are then grouped into levels (the modes of
their distribution, smoothed by the window-to-window noise) to give step heights below the
top level, and a plane is fitted to (x, y, depth) to give the surface's inclination (the
paper's 3-D regression).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from autofocus_node.laws import lorentz_fit

__all__ = ['Level', 'PlaneFit', 'TopographyResult', 'TopographySweep', 'fit_plane', 'levels']


@dataclass(frozen=True)
class Level:
    depth: float          # working distance in focus [m]
    windows: int
    spread: float         # standard deviation of its windows' depths [m]


@dataclass(frozen=True)
class PlaneFit:
    inclination: float    # angle between the surface and the image plane [rad]
    azimuth: float        # direction of steepest descent in the image (x towards y) [rad]
    rmse: float           # residual of the fit [m]


@dataclass
class TopographyResult:
    depth: np.ndarray              # (rows, cols) window depths [m], NaN where no peak
    window: tuple[int, int]        # window size (w, h) [px]
    levels: list[Level]
    plane: PlaneFit | None

    def depth_map(self, width: int, height: int) -> np.ndarray:
        """The window depths as a float32 image of the frame's size (NaN off the grid)."""
        out = np.full((height, width), np.nan, np.float32)
        ww, wh = self.window
        rows, cols = self.depth.shape
        out[:rows * wh, :cols * ww] = np.repeat(np.repeat(self.depth, wh, 0), ww, 1)
        return out

    def step_heights(self) -> list[float]:
        """Depth of each level below the top (shallowest) one [m]."""
        if not self.levels:
            return []
        top = self.levels[0].depth
        return [lv.depth - top for lv in self.levels[1:]]


def window_sharpness(img: np.ndarray, window: tuple[int, int]) -> np.ndarray:
    """Normalized variance of every window of a grid over the image: (rows, cols)."""
    ww, wh = window
    h, w = img.shape
    rows, cols = h // wh, w // ww
    a = img[:rows * wh, :cols * ww].astype(np.float32).reshape(rows, wh, cols, ww)
    mu = a.mean(axis=(1, 3))
    var = a.var(axis=(1, 3))
    return np.where(mu > 0, var / np.maximum(mu, 1e-12), 0.0)


class TopographySweep:
    def __init__(self, wd_lo: float, wd_hi: float, step: float, window: tuple[int, int]):
        if not (wd_hi > wd_lo and step > 0):
            raise ValueError('topography range needs wd_lo < wd_hi and a positive step')
        n = int(math.floor((wd_hi - wd_lo) / step)) + 1
        self.plan = [wd_lo + k * step for k in range(n)]     # increasing: from below
        self.window = window
        self.wds: list[float] = []
        self.values: list[np.ndarray] = []

    @property
    def total(self) -> int:
        return len(self.plan)

    def next_wd(self) -> float | None:
        k = len(self.wds)
        return self.plan[k] if k < len(self.plan) else None

    def add(self, wd: float, img: np.ndarray) -> None:
        self.wds.append(wd)
        self.values.append(window_sharpness(img, self.window))

    def result(self, dof: float, pixel_size: float, around: float = 1.5,
               prominence: float = 0.05) -> TopographyResult:
        """Per window, the peak of the Lorentzian fit to its samples within ``around`` DOF of
        its best one; then levels and the plane."""
        wds = np.array(self.wds)
        s = np.stack(self.values)                     # (k, rows, cols)
        k_best = np.argmax(s, axis=0)
        depth = np.full(k_best.shape, np.nan)
        for (r, c), k in np.ndenumerate(k_best):
            col = s[:, r, c]
            if k == 0 or k == len(wds) - 1 or col[k] < (1 + prominence) * np.median(col):
                continue
            near = np.abs(wds - wds[k]) <= around * dof
            peak, _ = lorentz_fit(wds[near], col[near], dof, 0.5)
            depth[r, c] = float(np.clip(peak, wds[near].min(), wds[near].max()))
        # Levels from the median-filtered map (3 × 3 windows: noise down, edges kept), leaving
        # out the windows beside a jump of more than two DOF, whose sharpness the strongly
        # defocused neighbour's light disturbs.
        smooth = median3(depth)
        near_jump = next_to_jump(smooth, 2 * dof)
        # The bandwidth: the scatter of the filtered windows. Neighbours in the filtered map
        # share six of their nine inputs, so their differences understate it; the raw
        # windows' scatter times √(π/18) (a 3 × 3 median's of Gaussian noise) does not (on the
        # step sample at ×3800, 32-px windows: 1.9 µm from the filtered map, 2.9 from the
        # raw one, and only the latter keeps the steps 503.5 and 515.3 µm in one level each).
        noise = max(grid_noise(smooth), math.sqrt(math.pi / 18) * grid_noise(depth))
        usable = smooth[np.isfinite(smooth) & ~near_jump]
        lv = levels(usable, max(noise, dof / 50), min_windows=max(2, int(0.03 * usable.size)))
        return TopographyResult(depth, self.window, lv, fit_plane(depth, self.window,
                                                                   pixel_size))


def next_to_jump(depth: np.ndarray, jump: float) -> np.ndarray:
    """Windows with a neighbour (8-connected) more than ``jump`` deeper or shallower."""
    rows, cols = depth.shape
    pad = np.pad(depth, 1, constant_values=np.nan)
    out = np.zeros(depth.shape, bool)
    for r in range(3):
        for c in range(3):
            with np.errstate(invalid='ignore'):
                out |= np.abs(pad[r:r + rows, c:c + cols] - depth) > jump
    return out


def median3(depth: np.ndarray) -> np.ndarray:
    """3 × 3 median of the window map, ignoring NaN (and the outside)."""
    rows, cols = depth.shape
    pad = np.pad(depth, 1, constant_values=np.nan)
    stack = np.stack([pad[r:r + rows, c:c + cols] for r in range(3) for c in range(3)])
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        out = np.nanmedian(stack, axis=0)
    return np.where(np.isfinite(depth), out, np.nan)


def grid_noise(depth: np.ndarray) -> float:
    """Robust r.m.s. noise of window depths: the median absolute difference between
    neighbouring windows (most neighbours are on the same level), / √2 × 1.4826."""
    d = np.concatenate([np.abs(np.diff(depth, axis=a)).ravel() for a in (0, 1)])
    d = d[np.isfinite(d)]
    return float(np.median(d) * 1.4826 / np.sqrt(2)) if d.size else 0.0


def levels(depths: np.ndarray, bandwidth: float, min_windows: int = 2) -> list[Level]:
    """Modes of the depth distribution (Gaussian kernel density of ``bandwidth``): each
    window goes to the nearest mode; a level is the median of its windows (robust to the
    few windows on the edge between two levels). Sorted from the top (smallest WD)."""
    d = np.sort(np.asarray(depths, dtype=float))
    if d.size == 0:
        return []
    grid = np.arange(d[0] - 3 * bandwidth, d[-1] + 3 * bandwidth, bandwidth / 10)
    dens = np.exp(-0.5 * ((grid[:, None] - d[None, :]) / bandwidth) ** 2).sum(axis=1)
    peaks = [grid[i] for i in range(1, len(grid) - 1)
             if dens[i] >= dens[i - 1] and dens[i] > dens[i + 1]]
    if not peaks:
        peaks = [float(np.median(d))]
    modes = np.array(peaks)
    owner = np.argmin(np.abs(d[:, None] - modes[None, :]), axis=1)
    out = []
    for k in range(len(modes)):
        g = d[owner == k]
        if g.size >= min_windows:
            out.append(Level(float(np.median(g)), int(g.size), float(g.std())))
    return sorted(out, key=lambda lv: lv.depth)


def fit_plane(depth: np.ndarray, window: tuple[int, int], pixel_size: float) -> PlaneFit | None:
    """Least-squares plane z = a x + b y + c through the window centres (metres)."""
    ww, wh = window
    rows, cols = np.nonzero(np.isfinite(depth))
    if rows.size < 3:
        return None
    x = (cols + 0.5) * ww * pixel_size
    y = (rows + 0.5) * wh * pixel_size
    z = depth[rows, cols]
    A = np.column_stack([x, y, np.ones_like(x)])
    coef = np.linalg.lstsq(A, z, rcond=None)[0]
    a, b = float(coef[0]), float(coef[1])
    rmse = float(np.sqrt(np.mean((A @ coef - z) ** 2)))
    return PlaneFit(math.atan(math.hypot(a, b)), math.atan2(b, a), rmse)
