"""Frames made independently of the simulator, for the pair estimate and stigmation tests:
random discs blurred by an exact anisotropic Gaussian (by FFT, on a larger field than the
frame, so the crop's borders are not periodic), plus white noise."""

from __future__ import annotations

import math

import numpy as np

PX, THETA, BEST = 50e-9, 5e-3, 9.6e-3
DOF = 2 * PX / THETA


class Discs:
    """A field of random discs and its frames at any working distance: Σ(Δz) of the module's
    model with Δz = BEST − W (in front of the focal plane when W > BEST), 0.5 px probe."""

    def __init__(self, n: int = 128, seed: int = 1, noise: float = 2.0, scale: float = 1.0):
        rng = np.random.default_rng(seed)
        big = n + 64
        yy, xx = np.mgrid[:big, :big]
        self.obj = np.zeros((big, big))
        for _ in range(300 * big * big // 16384):
            y, x = rng.uniform(0, big, 2)
            self.obj += (np.hypot(xx - x, yy - y) < rng.uniform(0.7, 4.0)) * rng.uniform(0.3, 1)
        self.n, self.noise, self.rng, self.scale = n, noise, rng, scale

    def frame(self, wd: float, astig=(0.0, 0.0)) -> np.ndarray:
        dz = BEST - wd
        k = (self.scale * THETA / 2 / PX) ** 2
        a0, a1 = astig
        S = (0.25 + k * (dz * dz + a0 * a0 + a1 * a1)) * np.eye(2) + \
            k * 2 * dz * np.array([[a0, a1], [a1, -a0]])
        big = self.obj.shape[0]
        fy = np.fft.fftfreq(big)[:, None]
        fx = np.fft.fftfreq(big)[None, :]
        q = S[0, 0] * fx * fx + 2 * S[0, 1] * fx * fy + S[1, 1] * fy * fy
        img = np.real(np.fft.ifft2(np.fft.fft2(self.obj) * np.exp(-2 * math.pi ** 2 * q)))
        img = 100 * img + self.rng.normal(0, self.noise, img.shape)
        return img[32:32 + self.n, 32:32 + self.n]
