"""Defocus and astigmatism from two frames at known working distances (ROS-free).

The column's spot is a Gaussian whose covariance at a defocus Δz (the frame's working distance
minus the in-focus one) is, with the beam semi-angle θ and a residual astigmatism
a = (a₀, a₁) in metres of focal difference (docs/INTERFACES.md, ``/sem/stigmator_cmd``):

    Σ(Δz) = [s₀² + (θ/2)²(Δz² + |a|²)] I + (θ/2)² 2Δz A,   A = [[a₀, a₁], [a₁, −a₀]].

A frame is the object convolved with that spot plus white noise, so its power spectrum is
P(f) = |O(f)|² exp(−4π² fᵀΣf) + N. For two frames of the same object at working distances
w₁ and w₂ the object cancels in the ratio of their noise-free spectra:

    ln(P₁ − N₁) − ln(P₂ − N₂) = −4π² fᵀ(Σ₁ − Σ₂) f
        = c₀ |f|² + c₁ (f_x² − f_y²) + c₂ 2 f_x f_y,
    c₀ = −π²θ² (Δ₁² − Δ₂²),   (c₁, c₂) = −2π²θ² (w₁ − w₂) (a₀, a₁),

with Δ₁² − Δ₂² = (w₁ − w₂)(w₁ + w₂ − 2W*). A weighted linear least-squares fit of
(c₀, c₁, c₂) over the frequencies where both frames carry signal gives the in-focus working
distance W* (sign included: no search) and both astigmatism terms, each with its standard
deviation from the fit's residuals. Nothing is assumed about the object; a shift between the
frames (drift) changes only the phases. This is the idea behind MAPFoSt (Binding, Mikula and
Denk, Microsc. Microanal. 2013), which fits the full MTF by maximum a posteriori; here the
Gaussian spot makes the log ratio linear in the three unknowns, so the fit is closed-form.

The sign of the defocus (which side of the focal plane a larger working distance moves the
surface to) and of the astigmatism axes are conventions of the instrument: ``PairOptics``
carries them, and ``tests/test_pair_focus.py`` checks them against the simulated column
(whose stigmator values, subtracted, cancel the estimate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ['PairEstimate', 'PairOptics', 'calibrated_focus', 'estimate_from_spectra',
           'estimate_pair', 'power_spectrum']

# a frequency is used where both frames' smoothed signal (power above the noise floor, over
# SMOOTH × SMOOTH neighbouring frequencies) is MIN_SNR times the noise floor
SMOOTH = 5
MIN_SNR = 3.0


@dataclass(frozen=True)
class PairOptics:
    pixel_size: float          # [m]
    semi_angle: float          # θ [rad]
    # Δz = sign · (W − W*), Δz > 0 behind the focal plane: a larger working distance puts
    # the focal plane deeper, so the surface in front of it (−1, the simulator's and the
    # physical convention; checked by tests/test_pair_focus.py)
    defocus_sign: float = -1.0
    astig_sign: tuple[float, float] = (1.0, 1.0)   # of (a₀, a₁) in image axes (x right, y down)


@dataclass(frozen=True)
class PairEstimate:
    wd: float                  # the in-focus working distance W* [m]
    wd_sigma: float            # its standard deviation [m]
    astigmatism: tuple[float, float]        # (a₀, a₁) [m of focal difference]
    astigmatism_sigma: tuple[float, float]  # [m]
    bins: int                  # frequency bins the fit used


def power_spectrum(img: np.ndarray) -> tuple[np.ndarray, float]:
    """Periodogram of a frame (its mean removed, its periodic component: no window),
    centred (fftshift), and its white-noise floor (the mean power of the outer frequencies,
    above 0.4 cycles per pixel, where a spot of σ >= 1 px leaves < 0.2 % of the signal)."""
    a = np.asarray(img, dtype=np.float64)
    if a.ndim != 2 or min(a.shape) < 16:
        raise ValueError(f'a frame of {a.shape} is too small for a spectrum (16 × 16 at least)')
    h, w = a.shape
    spec = np.fft.fftshift(np.abs(np.fft.fft2(_periodic(a - a.mean()))) ** 2) / (h * w)
    fx, fy = _frequencies((h, w))
    outer = np.hypot(fx, fy) > 0.4
    noise = float(np.mean(spec[outer])) if outer.any() else 0.0
    return spec, noise


def _periodic(u: np.ndarray) -> np.ndarray:
    """The periodic component of Moisan's periodic-plus-smooth decomposition (J. Math. Imaging
    Vis. 39, 2011): the frame less the smooth image whose Laplacian takes up the jumps
    between opposite borders. Its periodogram has no cross of leakage from the borders, and,
    unlike a window, it leaves every frequency where it was (a window convolves the spectrum,
    and across a steep blurred spectrum that biases every ratio toward 1)."""
    h, w = u.shape
    v = np.zeros_like(u)
    top = u[-1, :] - u[0, :]
    v[0, :] += top
    v[-1, :] -= top
    left = u[:, -1] - u[:, 0]
    v[:, 0] += left
    v[:, -1] -= left
    smooth = np.fft.fft2(v) / _laplacian((h, w))
    smooth[0, 0] = 0.0
    return u - np.real(np.fft.ifft2(smooth))


@lru_cache(maxsize=8)
def _laplacian(shape: tuple[int, int]) -> np.ndarray:
    """The discrete Laplacian's Fourier symbol for a frame of ``shape`` (1 at zero frequency,
    which the caller sets to 0 after dividing); one per frame size, kept (read only)."""
    h, w = shape
    q = np.arange(h)[:, None]
    r = np.arange(w)[None, :]
    den = 2.0 * np.cos(2.0 * np.pi * q / h) + 2.0 * np.cos(2.0 * np.pi * r / w) - 4.0
    den[0, 0] = 1.0
    den.flags.writeable = False
    return den


@lru_cache(maxsize=8)
def _frequencies(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """f_x, f_y [cycles per pixel] of every periodogram bin (centred, as power_spectrum);
    one pair per frame size, kept (read only)."""
    h, w = shape
    fy = np.fft.fftshift(np.fft.fftfreq(h))[:, None] * np.ones((1, w))
    fx = np.fft.fftshift(np.fft.fftfreq(w))[None, :] * np.ones((h, 1))
    fx.flags.writeable = fy.flags.writeable = False
    return fx, fy


def _smooth(a: np.ndarray) -> np.ndarray:
    """Mean over SMOOTH × SMOOTH neighbouring bins (edges: the bins there are)."""
    k = SMOOTH // 2
    c = np.pad(a, k, mode='edge').cumsum(0).cumsum(1)
    c = np.pad(c, ((1, 0), (1, 0)))
    n = SMOOTH
    return (c[n:, n:] - c[:-n, n:] - c[n:, :-n] + c[:-n, :-n]) / (n * n)


def estimate_pair(img1: np.ndarray, wd1: float, img2: np.ndarray, wd2: float,
                  optics: PairOptics) -> PairEstimate | None:
    """W* and the astigmatism from frames ``img1`` at working distance ``wd1`` and ``img2``
    at ``wd2`` (the same region of the same object, same size); None when fewer than 12
    frequencies carry signal in both frames (both far out of focus, or no texture)."""
    return estimate_from_spectra(power_spectrum(img1), wd1, power_spectrum(img2), wd2, optics)


def estimate_from_spectra(s1: tuple[np.ndarray, float], wd1: float,
                          s2: tuple[np.ndarray, float], wd2: float,
                          optics: PairOptics) -> PairEstimate | None:
    """``estimate_pair`` from the frames' ``power_spectrum`` results (a law that pairs one
    frame with several others computes each frame's spectrum once).

    Per frequency, y = ln P₁ − ln P₂ (the log of a periodogram bin scatters by π/√6 about
    the log of its mean minus Euler's γ, the same for both frames, so the difference is
    unbiased), less the noise floor's share, ln(1 + N/Ŝ), from the smoothed signal Ŝ. The
    frequencies used are chosen on the smoothed spectra, not on the bins' own powers (a bin
    chosen because its own power came out high is biased), and are not pooled (the log of a
    mean over bins whose exponents differ is not the mean of their logs, which flattens the
    steeper, more blurred frame's decay)."""
    (p1, n1), (p2, n2) = s1, s2
    if p1.shape != p2.shape:
        raise ValueError(f'frames of different sizes: {p1.shape} and {p2.shape}')
    if wd1 == wd2:
        raise ValueError('the two frames are at the same working distance')
    # the same beam and dwell: the same white noise. The sharper frame's outer frequencies
    # still hold some signal, the blurred one's none: its floor is the pair's
    n1 = n2 = min(n1, n2)
    h, w = p1.shape
    fx, fy = _frequencies((h, w))
    f2 = fx * fx + fy * fy
    sm1, sm2 = _smooth(p1) - n1, _smooth(p2) - n2
    # one half of the plane (the periodogram of a real image is symmetric), and not the
    # lowest frequencies, where the mean removal and the smooth component taken off live
    use = (fy > 0) | ((fy == 0) & (fx > 0))
    use &= f2 > (4.0 / min(h, w)) ** 2
    use &= (sm1 > MIN_SNR * n1) & (sm2 > MIN_SNR * n2) & (p1 > 0) & (p2 > 0)
    if int(use.sum()) < 12:
        return None
    y = (np.log(p1[use]) - np.log(p2[use]) - np.log1p(n1 / sm1[use])
         + np.log1p(n2 / sm2[use]))
    px2 = optics.pixel_size ** 2
    X = np.stack([f2[use], (fx * fx - fy * fy)[use], (2.0 * fx * fy)[use]], axis=1) / px2
    scale = np.abs(X).max(axis=0)
    scale[scale == 0] = 1.0
    coef, *_ = np.linalg.lstsq(X / scale, y, rcond=None)
    resid = y - (X / scale) @ coef
    dof = max(len(y) - 3, 1)
    var = float(resid @ resid) / dof
    try:
        cov = np.linalg.inv((X / scale).T @ (X / scale)) * var / np.outer(scale, scale)
    except np.linalg.LinAlgError:
        return None
    coef = coef / scale
    th2 = optics.semi_angle ** 2
    dw = wd1 - wd2
    # c₀ = −π²θ² (w₁ − w₂)(w₁ + w₂ − 2W*)  (Δ = sign · (W − W*) squares the sign away)
    k0 = -math.pi ** 2 * th2 * dw
    wd = 0.5 * (wd1 + wd2 - coef[0] / k0)
    wd_sigma = 0.5 * math.sqrt(cov[0, 0]) / abs(k0)
    # (c₁, c₂) = −2π²θ² (Δ₁ − Δ₂) (a₀, a₁), Δ₁ − Δ₂ = sign · (w₁ − w₂)
    k1 = -2.0 * math.pi ** 2 * th2 * optics.defocus_sign * dw
    a = (optics.astig_sign[0] * coef[1] / k1, optics.astig_sign[1] * coef[2] / k1)
    a_sigma = (math.sqrt(cov[1, 1]) / abs(k1), math.sqrt(cov[2, 2]) / abs(k1))
    return PairEstimate(float(wd), float(wd_sigma), (float(a[0]), float(a[1])),
                        (float(a_sigma[0]), float(a_sigma[1])), int(use.sum()))


def calibrated_focus(records, dof: float) -> tuple[float, float] | None:
    """W* and the spot's scale κ from several pairs' estimates, ``records`` of (midpoint m,
    estimate Ŵ, its σ) [m]. A pair's estimate is made for the nominal spot; with a column
    whose spot variance per defocus² is κ times the nominal (θ/2)² (a spot 1.3× wider:
    1.69; a disc rather than a Gaussian: more), m − Ŵ = κ (m − W*). Two pairs or more whose
    midpoints lie half a DOF apart or more give κ and W* by weighted least squares; None
    with fewer, or a κ outside [0.3, 5] (no fit to trust)."""
    if len(records) < 2:
        return None
    m = np.array([r[0] for r in records], dtype=float)
    if np.ptp(m) < 0.5 * dof:
        return None
    u = m - np.array([r[1] for r in records], dtype=float)
    w = 1.0 / np.maximum(np.array([r[2] for r in records], dtype=float), 1e-3 * dof) ** 2
    A = np.stack([m, np.ones_like(m)], axis=1) * np.sqrt(w)[:, None]
    (kappa, b), *_ = np.linalg.lstsq(A, u * np.sqrt(w), rcond=None)
    if not 0.3 <= kappa <= 5.0:
        return None
    return float(-b / kappa), float(kappa)
