"""Focus measures (ROS-free), each on a region of interest of a grey image.

- ``normalized_variance`` — S = Σ(I − μ)² / (M N μ), eq. 1 of the autofocus paper (default);
- ``brenner`` — mean of (I(x + 2) − I(x))² along the lines (Brenner et al. 1976);
- ``tenengrad`` — mean squared Sobel gradient magnitude (Tenenbaum 1970);
- ``laplacian_variance`` — variance of the Laplacian (Pech-Pacheco et al. 2000);
- ``vollath_f4`` — autocorrelation Σ I(x)I(x + 1) − Σ I(x)I(x + 2), per pixel (Vollath 1987).

All are computed on float32 copies of the ROI with OpenCV, under a millisecond at 512²
(benchmarks/autofocus.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np

__all__ = ['MEASURES', 'RoiError', 'check_roi', 'crop', 'sharpness']


class RoiError(ValueError):
    """An ROI that does not fit the image."""


def check_roi(roi: Sequence[int], width: int, height: int) -> tuple[int, int, int, int]:
    """The ROI [x, y, w, h] as ints, if it is a window of at least 3×3 inside the frame."""
    if len(roi) != 4:
        raise RoiError(f'roi needs [x, y, w, h], got {list(roi)}')
    x, y, w, h = (int(v) for v in roi)
    if w < 3 or h < 3 or x < 0 or y < 0 or x + w > width or y + h > height:
        raise RoiError(f'roi [{x}, {y}, {w}, {h}] does not fit a {width}×{height} image')
    return x, y, w, h


def crop(img: np.ndarray, roi: Sequence[int] | None) -> np.ndarray:
    """The ROI [x, y, w, h] (pixels; empty or None: the whole image)."""
    if not roi:
        return img
    x, y, w, h = check_roi(roi, img.shape[1], img.shape[0])
    return img[y:y + h, x:x + w]


def normalized_variance(a: np.ndarray) -> float:
    mean, std = cv2.meanStdDev(a)
    mu = float(mean[0, 0])
    return float(std[0, 0]) ** 2 / mu if mu > 0 else 0.0


def brenner(a: np.ndarray) -> float:
    f = a.astype(np.float32)
    d = f[:, 2:] - f[:, :-2]
    return float(cv2.mean(d * d)[0])


def tenengrad(a: np.ndarray) -> float:
    f = a.astype(np.float32)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3)
    return float(cv2.mean(gx * gx + gy * gy)[0])


def laplacian_variance(a: np.ndarray) -> float:
    lap = cv2.Laplacian(a.astype(np.float32), cv2.CV_32F)
    _, std = cv2.meanStdDev(lap)
    return float(std[0, 0]) ** 2


def vollath_f4(a: np.ndarray) -> float:
    f = a.astype(np.float32)
    return float(cv2.mean(f[:, :-2] * (f[:, 1:-1] - f[:, 2:]))[0])


MEASURES: dict[str, Callable[[np.ndarray], float]] = {
    'normalized_variance': normalized_variance,
    'brenner': brenner,
    'tenengrad': tenengrad,
    'laplacian_variance': laplacian_variance,
    'vollath_f4': vollath_f4,
}


def sharpness(img: np.ndarray, measure: str = 'normalized_variance',
              roi: Sequence[int] | None = None) -> float:
    if measure not in MEASURES:
        raise ValueError(f'unknown sharpness {measure!r}; valid: {", ".join(MEASURES)}')
    return MEASURES[measure](crop(img, roi))
