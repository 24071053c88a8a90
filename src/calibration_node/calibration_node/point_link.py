"""Point-link calibration (ROS-free): the robot's kinematics from configurations that all
hold the TCP on one fixed point.

The acquisition keeps the object at the same 3-D point (image centre, reference depth) for
every orientation of the revolute joints, so the true TCP positions x(q_c) coincide. With
the model's TCP x(q_c, ξ), the paper's pairwise cost Σ_{a<b} ‖x_a − x_b‖² equals
N · Σ_c ‖x_c − p‖² at its minimum over p; we solve the second form, one residual per
configuration and the fixed point p as three extra unknowns (O(N)).

- Forward kinematics and the exact Jacobian with respect to every Khalil–Kleinfinger
  parameter come from the project's one kinematic model (``sem_core.kinematics``, on
  Pinocchio): Pinocchio's kinematic regressor gives the TCP's variation per variation of each
  joint placement (a twist in that placement's frame), chain-ruled to the five parameters of
  the placement rot(y, β) rot(x, α) trans(x, d) rot(z, θ) trans(z, r): the derivative by the
  amplitude a of the factor E_k = exp(a t_k) (t_k its unit twist) is the twist Ad(S_k⁻¹) t_k,
  S_k the product of the factors after it (checked against central differences, tested).
- Identifiability: the Jacobian at the nominal model, with p projected out and columns scaled
  to unit norm, is factorised by QR with column pivoting; parameters whose pivots fall below
  ``rank_tol`` of the largest are unidentifiable and kept at nominal.
- Levenberg–Marquardt (scipy ``least_squares``, method ``lm``) on the identifiable set and p;
  outlier configurations (robust z-score of their residual > ``outlier_z``) removed and the
  fit repeated; standard deviations from the covariance s² (JᵀJ)⁻¹; k-fold validation of the
  predicted TCP spread on held-out configurations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from sem_core.kinematics import JointParams, KinematicModel

__all__ = [
    'PAPER_RANGES',
    'SIM_BEAM',
    'WEIGHTINGS',
    'CalibrationResult',
    'DatasetError',
    'PointLinkSolver',
    'calibrated_model',
    'forward',
    'load_dataset',
    'open_loop_error',
    'parse_known_length',
    'random_orientations',
    'save_dataset',
    'synthetic_dataset',
]

# How the residuals of the configurations are weighed: 'estimated' (by the inverse of their
# own 3 × 3 covariance, re-estimated after each fit) or 'none' (plain least squares).
WEIGHTINGS = ('estimated', 'none')

# The simulated SEM's beam in the robot's base frame: config/sem_camera_node.yaml pitches the
# base by π/2 (robot_base_pose), so the beam runs along base x and the image axes along base
# z and y (the solver finds it from the data alone: its residuals scatter most along it).
SIM_BEAM = (1.0, 0.0, 0.0)

# The paper's rotation ranges: j4 = ry 6°, j5 = rz 7.5°, j6 = rx 75° (peak to peak).
PAPER_RANGES = np.radians([6.0, 7.5, 75.0])

# fewer identifiable parameters than this and the data set does not describe the robot: 30
# identical rows leave 3, all-zero rows 2 (a rotation seen at one angle only); a data set over
# the paper's ranges has 15
MIN_IDENTIFIABLE = 6

# The elementary motions of a joint placement, in the order of β, α, d, θ, r: each one's
# twist (linear, angular) per unit amplitude.
_KINDS = ('ry', 'rx', 'tx', 'rz', 'tz')
_TWIST = {'rx': (0, 0, 0, 1, 0, 0), 'ry': (0, 0, 0, 0, 1, 0), 'rz': (0, 0, 0, 0, 0, 1),
          'tx': (1, 0, 0, 0, 0, 0), 'tz': (0, 0, 1, 0, 0, 0)}


class DatasetError(ValueError):
    """A data set that cannot be used; the message says why."""


def load_dataset(path: str | Path, names: Sequence[str]) -> np.ndarray:
    """(N, len(names)) joint positions from the CSV of INTERFACES.md (a header naming the
    robot model's joints ``names``, SI units; other columns are ignored)."""
    path = Path(path)
    try:
        lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise DatasetError(f'{path}: {exc.strerror or exc}') from None
    if not lines:
        raise DatasetError(f'{path}: empty file')
    header = [h.strip() for h in lines[0].split(',')]
    missing = [c for c in names if c not in header]
    if missing:
        raise DatasetError(f'{path}: missing column(s) {", ".join(missing)} (header: '
                           f'{",".join(header)})')
    idx = [header.index(c) for c in names]
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        cells = ln.split(',')
        try:
            vals = [float(cells[i]) for i in idx]
        except (IndexError, ValueError):
            raise DatasetError(f'{path}:{n}: not {len(header)} numbers: {ln!r}') from None
        if not all(math.isfinite(v) for v in vals):
            raise DatasetError(f'{path}:{n}: non-finite value in {ln!r}')
        rows.append(vals)
    return np.array(rows, dtype=float).reshape(-1, len(idx))


def save_dataset(path: str | Path, q: np.ndarray, names: Sequence[str],
                 extra: dict[str, np.ndarray] | None = None) -> None:
    """Write configurations (columns: the model's joint ``names``, then optional extra
    columns) as the INTERFACES.md CSV."""
    q = np.asarray(q, dtype=float)
    cols = list(names) + list(extra or {})
    data = np.column_stack([q] + [np.asarray(v, dtype=float) for v in (extra or {}).values()])
    lines = [','.join(cols)] + [','.join(repr(float(v)) for v in row) for row in data]
    Path(path).write_text('\n'.join(lines) + '\n')


# -- kinematics and the parameter Jacobian ---------------------------------------------------

def _elementary(kind: str, a: float) -> pin.SE3:
    twist = np.array(_TWIST[kind], dtype=float) * a
    return pin.exp6(pin.Motion(twist[:3], twist[3:]))


def _placement_twists(params: np.ndarray) -> np.ndarray:
    """(6, 5): the twist, in the placement's own frame, of a unit change of each of its five
    parameters (β, α, d, θ, r)."""
    out = np.zeros((6, 5))
    suffix = pin.SE3.Identity()
    for k in range(4, -1, -1):
        out[:, k] = suffix.inverse().action @ np.array(_TWIST[_KINDS[k]], dtype=float)
        suffix = _elementary(_KINDS[k], params[k]) * suffix
    return out


def forward(xi: np.ndarray, types: list[str], q: np.ndarray, jacobian: bool = False):
    """TCP positions (N, 3) for parameters ξ (5 per joint, then the tool, then optionally one
    gain per joint: the joint value enters as gain × q) and joints q (N, n); with
    ``jacobian``, also ∂x/∂ξ (N, 3, len ξ)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n_cfg, n_j = q.shape
    xi = np.asarray(xi, dtype=float)
    n_base = 5 * n_j + 3
    gains = xi[n_base:n_base + n_j] if len(xi) > n_base else np.ones(n_j)
    model = KinematicModel([JointParams(f'j{j + 1}', types[j], *map(float, xi[5 * j:5 * j + 5]))
                            for j in range(n_j)], xi[5 * n_j:n_base])
    pm, data = model.model, model.data
    tcp = pm.frames[model.tcp_frame]
    last, tool = tcp.parentJoint, tcp.placement
    x = np.empty((n_cfg, 3))
    if jacobian:
        J = np.zeros((n_cfg, 3, len(xi)))
        # the regressor's columns are the six twist components of each joint placement
        C = np.zeros((6 * n_j, 5 * n_j))
        for j in range(n_j):
            C[6 * j:6 * j + 6, 5 * j:5 * j + 5] = _placement_twists(xi[5 * j:5 * j + 5])
    for i in range(n_cfg):
        pin.forwardKinematics(pm, data, q[i] * gains)
        M = data.oMi[last]
        x[i] = M.act(tool.translation)
        if jacobian:
            K = pin.computeJointKinematicRegressor(pm, data, last,
                                                   pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, tool)
            J[i, :, :5 * n_j] = K[:3] @ C
            J[i, :, 5 * n_j:n_base] = M.rotation
    if not jacobian:
        return x
    if len(xi) > n_base:      # ∂x/∂g_j = ∂x/∂(the offset its value is added to) · q_j
        for j in range(n_j):
            k = 5 * j + (3 if types[j] == 'revolute' else 4)
            J[:, :, n_base + j] = J[:, :, k] * q[:, j, None]
    return x, J


# -- the solver ------------------------------------------------------------------------------

@dataclass
class CalibrationResult:
    model: KinematicModel
    names: list[str]
    nominal: np.ndarray
    xi: np.ndarray
    sigma: np.ndarray                  # NaN for parameters kept at nominal
    identifiable: np.ndarray           # bool per parameter
    point: np.ndarray                  # the fixed point p (base frame)
    residuals: np.ndarray              # (N,) ‖x_c − p‖ of every configuration [m]
    used: np.ndarray                   # bool per configuration (False: rejected outlier)
    nominal_spread: float              # r.m.s. ‖x_c − mean‖ with the nominal model [m]
    spread: float                      # same with the calibrated model, used configurations
    condition: float                   # scaled condition number of the identifiable set
    holdout: float = math.nan          # k-fold r.m.s. held-out spread [m]
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)
    weighting: str = 'none'
    noise: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))  # principal std [m]
    noise_axes: np.ndarray = field(default_factory=lambda: np.eye(3))      # their axes (columns)


def parse_known_length(text: str) -> tuple[str, float] | None:
    """``NAME=VALUE`` (a length parameter of the model and its known value [m], e.g.
    ``tool.y=-6.3e-3``) → (name, value); empty → None. ValueError with the reason."""
    text = text.strip()
    if not text:
        return None
    name, sep, value = text.partition('=')
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not sep or not name.strip() or not math.isfinite(number):
        raise ValueError(f'known length {text!r}: expected NAME=VALUE with VALUE in metres, '
                         'e.g. tool.y=-6.3e-3')
    return name.strip(), number


class PointLinkSolver:
    """``free_gains``: the stage gains (joint value scales of the prismatic joints) are
    calibrated too, which needs ``known_length`` = (name, value): one length parameter of the
    model known from elsewhere, kept at that value, that fixes the scale."""

    def __init__(self, nominal: KinematicModel, rank_tol: float = 1e-6,
                 outlier_z: float = 5.0, free_gains: bool = False,
                 known_length: tuple[str, float] | None = None, exact_jacobian: bool = True,
                 weighting: str = 'estimated'):
        if weighting not in WEIGHTINGS:
            raise ValueError(f'weighting {weighting!r}: one of {", ".join(WEIGHTINGS)}')
        if free_gains and known_length is None:
            raise ValueError('freeing the stage gains needs a known length: with all gains '
                             'free the point-link cost has an exact scale symmetry (every '
                             'TCP distance shrinks with the robot) and the solver would shrink '
                             'it; give known_length or keep the gains fixed')
        self.nominal = nominal
        self.types = [j.type for j in nominal.joints]
        self.names = KinematicModel.parameter_names(nominal.names)
        self.xi0 = nominal.parameter_vector()
        self.free_gains = free_gains
        self.known: int | None = None             # index of the known length, if given
        # one gain per joint in ξ, after the tool, when they are freed (the stages') or not
        # all 1 (then fixed)
        self.n_base = 5 * len(self.types) + 3
        self.gains_in_xi = free_gains or bool(np.any(nominal.gains != 1.0))
        if self.gains_in_xi:
            self.names += [f'{n}.gain' for n in nominal.names]
            self.xi0 = np.r_[self.xi0, nominal.gains]
        if known_length is not None:
            name, value = known_length[0], float(known_length[1])
            lengths = [n for n in self.names if _is_length(n)]
            if name not in lengths:
                raise ValueError(f'known length {name!r}: not a length of the model (one of '
                                 f'{", ".join(lengths)})')
            if not (math.isfinite(value) and value != 0.0):
                raise ValueError(f'known length {name} = {value!r}: needs a non-zero number')
            self.known = self.names.index(name)
            self.xi0[self.known] = value
        self.scale = np.where([_is_length(n) for n in self.names], 1e-3, 1.0)   # LM in mm, rad
        self.rank_tol, self.outlier_z = rank_tol, outlier_z
        self.exact_jacobian = exact_jacobian        # False: finite differences (a baseline)
        self.weighting = weighting

    # -- pieces ----------------------------------------------------------------------------

    def tcp(self, xi: np.ndarray, q: np.ndarray) -> np.ndarray:
        return forward(xi, self.types, q)

    def model(self, xi: np.ndarray) -> KinematicModel:
        """The kinematic model of parameter vector ξ (with its gains when they are free)."""
        model = self.nominal.from_vector(xi[:self.n_base])
        return model.with_gains(xi[self.n_base:]) if self.gains_in_xi else model

    def identifiable(self, q: np.ndarray) -> tuple[np.ndarray, float]:
        """Identifiable parameters for the revolute angles of q (bool mask), and the scaled
        condition number of that set (p projected out).

        The structure is analysed where the problem is consistent: the nominal model with its
        stages solved so that its own TCP stays on one point for every configuration (as
        they are at the solution). Analysed at the raw nominal residuals instead, a rotation
        of the whole robot would look observable through the spread of a wrong model.
        """
        start = self.model(self.xi0)
        p = start.tcp_position(q[0])
        qc = np.array([start.inverse_position(p, qi) for qi in q])
        _, J = forward(self.xi0, self.types, qc, jacobian=True)
        Jc = J - J.mean(axis=0, keepdims=True)          # p absorbs the mean of each row
        A = Jc.reshape(-1, J.shape[2])
        norms = np.linalg.norm(A, axis=0)
        live = norms > 1e-12 * max(norms.max(), 1e-300)
        usable = live & ~self._fixed()
        As = np.where(usable, A / np.where(live, norms, 1.0), 0.0)
        if self.free_gains:
            self._check_known_length(As, usable)
        # imported here: scipy costs the node's start about a second
        from scipy.linalg import qr
        _, R, piv = qr(As, mode='economic', pivoting=True)
        diag = np.abs(np.diag(R))
        rank = int(np.sum(diag > self.rank_tol * diag[0]))
        mask = np.zeros(len(self.xi0), dtype=bool)
        mask[piv[:rank]] = True
        mask &= usable
        sv = np.linalg.svd(As[:, mask], compute_uv=False)
        return mask, float(sv[0] / sv[-1]) if len(sv) else math.inf

    def _fixed(self) -> np.ndarray:
        """Parameters never freed: the known length, and the revolute joints' gains (their
        values are angles, which no length scales)."""
        fixed = np.zeros(len(self.xi0), dtype=bool)
        if self.known is not None:
            fixed[self.known] = True
        if self.gains_in_xi:
            fixed[self.n_base:] = [t == 'revolute' or not self.free_gains for t in self.types]
        return fixed

    def _check_known_length(self, As: np.ndarray, usable: np.ndarray) -> None:
        """With the stage gains free the known length must fix the scale: scaling every
        length and stage gain by s scales every TCP (x → s x), a null direction of the
        point-link cost at its solution, and fixing one length removes it only if no other
        free length can take its part (tool.z and j6.r both translate along the last axis:
        knowing one, the other still scales). Refused when a null direction of the scaled
        Jacobian of the free parameters still moves the gains."""
        cols = np.nonzero(usable)[0]
        _, S, Vt = np.linalg.svd(As[:, cols], full_matrices=False)
        gains = np.array([self.names[i].endswith('.gain') for i in cols])
        for sv, v in zip(S, Vt, strict=True):
            if sv <= self.rank_tol * S[0] and np.max(np.abs(v[gains])) > 0.1:
                big = cols[np.argsort(-np.abs(v))[:4]]
                known = self.names[self.known] if self.known is not None else '(none)'
                raise ValueError(f'known length {known} does not fix the '
                                 'scale of the free stage gains: they still scale together '
                                 f'with {", ".join(self.names[i] for i in big)}; give a '
                                 'length no other parameter can take the part of')

    def fit_subset(self, q: np.ndarray, prefixes: tuple[str, ...] = ('tool.',)) -> KinematicModel:
        """The nominal model with only the parameters named by ``prefixes`` fitted to q (by
        default the tool: three parameters plus the fixed point, from as few as three
        configurations) — the acquisition's running model between legs."""
        mask = np.array([n.startswith(prefixes) for n in self.names])
        xi, _, _ = self._fit(np.asarray(q, dtype=float), mask, self.xi0)
        return self.model(xi)

    def _fit(self, q: np.ndarray, mask: np.ndarray, xi_start: np.ndarray,
             whiten: np.ndarray | None = None):
        """LM on the parameters of ``mask`` and p; residuals W (x_c − p) with the 3 × 3
        whitening W (identity if None), so that Σ⁻¹-weighted errors are minimised."""
        W = np.eye(3) if whiten is None else np.asarray(whiten, dtype=float)
        free = np.nonzero(mask)[0]
        scale = self.scale[free]
        p0 = self.tcp(xi_start, q).mean(axis=0)

        def unpack(z):
            xi = xi_start.copy()
            xi[free] = z[:len(free)] * scale
            return xi, z[len(free):] * 1e-3

        def fun(z):
            xi, p = unpack(z)
            return ((self.tcp(xi, q) - p) @ W.T).ravel() * 1e6          # µm

        def jac(z):
            xi, _ = unpack(z)
            _, J = forward(xi, self.types, q, jacobian=True)
            J = np.einsum('ij,njk->nik', W, J[:, :, free] * scale)
            out = np.zeros((3 * len(q), len(z)))
            out[:, :len(free)] = J.reshape(3 * len(q), -1)
            out[:, len(free):] = np.tile(-W, (len(q), 1)) * 1e-3
            return out * 1e6

        from scipy.optimize import least_squares
        z0 = np.r_[xi_start[free] / scale, p0 * 1e3]
        res = least_squares(fun, z0, jac=jac if self.exact_jacobian else '2-point',
                            method='lm', xtol=1e-12, ftol=1e-12,
                            gtol=1e-12, max_nfev=200)
        xi, p = unpack(res.x)
        Jz = res.jac / 1e6
        dof = max(3 * len(q) - len(z0), 1)
        s2 = float(np.sum((res.fun / 1e6) ** 2) / dof)
        try:
            cov = np.linalg.inv(Jz.T @ Jz) * s2
            sig = np.sqrt(np.clip(np.diag(cov)[:len(free)], 0, None)) * scale
        except np.linalg.LinAlgError:
            sig = np.full(len(free), math.nan)
        return xi, p, sig

    # -- the whole calibration ---------------------------------------------------------------

    def solve(self, q: np.ndarray, folds: int = 5, seed: int = 0) -> CalibrationResult:
        t0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        warnings = []
        if len(q) == 0:
            raise ValueError('no configurations in the data set')
        mask, cond = self.identifiable(q)
        n_free = int(mask.sum())
        if n_free < MIN_IDENTIFIABLE:
            raise ValueError(f'only {n_free} of {len(mask)} parameters identifiable from '
                             f'{len(q)} configurations (at least {MIN_IDENTIFIABLE}): they do '
                             'not span the joints\' ranges (identical or all-zero rows?)')
        if len(q) < n_free or 3 * (len(q) - 1) <= n_free:
            raise ValueError(f'{len(q)} configurations for {n_free} identifiable parameters '
                             f'(+3 for the fixed point): need more configurations than '
                             f'parameters')
        if cond > 1e4:
            warnings.append(f'scaled condition number {cond:.3g} of the identifiable set: '
                            'weakly observable parameters; widen the joint ranges')
        used = np.ones(len(q), dtype=bool)
        W, noise, axes = np.eye(3), np.full(3, math.nan), np.eye(3)
        xi, p, sig = self._fit(q, mask, self.xi0)
        for _ in range(3):                               # outlier rejection, then refit
            if self.weighting == 'estimated':
                xi, p, sig, W, noise, axes = self._reweight(q[used], mask, xi, p, sig, n_free)
            r = np.linalg.norm((self.tcp(xi, q) - p) @ W.T, axis=1)
            med = np.median(r[used])
            mad = 1.4826 * np.median(np.abs(r[used] - med)) or 1e-30
            out = used & ((r - med) / mad > self.outlier_z)
            if not out.any() or used.sum() - out.sum() < n_free:
                break
            used &= ~out
            xi, p, sig = self._fit(q[used], mask, xi, W)
        r = np.linalg.norm(self.tcp(xi, q) - p, axis=1)
        if (~used).any():
            warnings.append(f'rejected {int((~used).sum())} outlier configuration(s): '
                            f'{np.nonzero(~used)[0].tolist()}')
        sigma = np.full(len(self.xi0), math.nan)
        sigma[mask] = sig
        x_nom = self.tcp(self.xi0, q)
        x_cal = self.tcp(xi, q[used])
        result = CalibrationResult(
            self.model(xi), self.names, self.xi0.copy(), xi, sigma, mask, p, r,
            used, _spread(x_nom), _spread(x_cal), cond, warnings=warnings,
            weighting=self.weighting, noise=noise, noise_axes=axes)
        if folds >= 2 and used.sum() >= 2 * folds and used.sum() // folds >= 1:
            result.holdout = self._kfold(q[used], mask, folds, seed, W)
        result.seconds = time.perf_counter() - t0
        return result

    def _reweight(self, q, mask, xi, p, sig, n_free):
        """Feasible generalised least squares: the 3 × 3 covariance of the residuals x_c − p
        (for the degrees of freedom the fit took), its inverse square root as the whitening,
        refit; twice. Centring holds x and y to a fraction of a pixel while depth comes from
        focus, so the errors are strongly anisotropic (principal standard deviations of 0.06,
        0.09 and 1.41 µm in an experiment's data set, the largest along the beam), and
        weighing each direction by its own scatter is the maximum-likelihood fit. Returns
        (ξ, p, σ, W, principal std [m], their axes as columns, base frame)."""
        dof = max(3 * len(q) - n_free - 3, 1)
        for _ in range(2):
            r = self.tcp(xi, q) - p
            C = r.T @ r * 3 / dof                        # the fit's lost degrees of freedom
            w, V = np.linalg.eigh(C)
            if w[-1] <= 1e-30:                       # noise-free data: nothing to weigh
                return xi, p, sig, np.eye(3), np.zeros(3), np.eye(3)
            w = np.maximum(w, w[-1] * 1e-6)            # a direction without scatter
            sd = np.sqrt(w)
            W = V @ np.diag(1.0 / sd) @ V.T * sd[0]     # unit weight on the best axis
            xi, p, sig = self._fit(q, mask, xi, W)
        return xi, p, sig, W, sd, V

    def _kfold(self, q: np.ndarray, mask: np.ndarray, folds: int, seed: int,
               W: np.ndarray | None = None) -> float:
        """r.m.s. distance of held-out configurations' predicted TCP from the fixed point
        fitted on the other folds (with the whole fit's weighting W)."""
        idx = np.random.default_rng(seed).permutation(len(q))
        errs = []
        for k in range(folds):
            test = idx[k::folds]
            train = np.setdiff1d(idx, test)
            xi, p, _ = self._fit(q[train], mask, self.xi0, W)
            errs.append(np.linalg.norm(self.tcp(xi, q[test]) - p, axis=1))
        return float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))


def random_orientations(n: int, seed: int = 0, ranges=PAPER_RANGES) -> np.ndarray:
    """(n, 6) configurations with the revolute joints uniform over ±ranges/2 (prismatic 0)."""
    q = np.zeros((n, 6))
    q[:, 3:] = np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3)) * ranges
    return q


def synthetic_dataset(true: KinematicModel, n: int, seed: int = 0, xy_noise: float = 0.1e-6,
                      z_noise: float = 0.5e-6, ranges=PAPER_RANGES,
                      beam=SIM_BEAM, orientations: np.ndarray | None = None) -> np.ndarray:
    """What a point-link acquisition records with a robot whose kinematics are ``true``: for
    random orientations (or the given (n, 3) revolute ``orientations``), the stages that hold
    the TCP on its home point up to a centring error (``xy_noise`` in the image plane,
    ``z_noise`` along the ``beam``, from focus)."""
    rng = np.random.default_rng(seed + 1)
    p = true.tcp_position(np.zeros(6))
    b = np.asarray(beam, dtype=float) / np.linalg.norm(beam)
    # an orthonormal frame whose last axis is the beam
    frame = np.linalg.qr(np.column_stack([b, np.eye(3)]))[0][:, :3]
    frame = np.roll(frame, -1, axis=1)
    out = []
    if orientations is None:
        configurations = random_orientations(n, seed, ranges)
    else:
        configurations = np.zeros((len(orientations), 6))
        configurations[:, 3:] = orientations
    for q in configurations:
        e = frame @ rng.normal(0, [xy_noise, xy_noise, z_noise])
        out.append(true.inverse_position(p + e, q))
    return np.array(out)


def open_loop_error(model: KinematicModel, true: KinematicModel, n: int = 40,
                    seed: int = 99, ranges=PAPER_RANGES) -> float:
    """Open-loop rotation about the object: the largest distance of the true TCP from its
    start when the stages come from ``model``'s inverse kinematics (its own TCP held still)
    over ``n`` new orientations [m]."""
    q0 = np.zeros(6)
    p_model, p_true = model.tcp_position(q0), true.tcp_position(q0)
    worst = 0.0
    for q in random_orientations(n, seed, ranges):
        q = model.inverse_position(p_model, q)
        worst = max(worst, float(np.linalg.norm(true.tcp_position(q) - p_true)))
    return worst


def _spread(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((x - x.mean(axis=0)) ** 2, axis=1))))


def _is_length(name: str) -> bool:
    """A parameter name of a length: a joint's d or r, or a tool coordinate."""
    return name.endswith(('.d', '.r')) or name.startswith('tool.')


def _is_angle(name: str) -> bool:
    """A parameter name of an angle: a joint's β, α or θ."""
    return name.endswith(('.beta', '.alpha', '.theta'))


def calibrated_model(res: CalibrationResult) -> KinematicModel:
    """The calibrated model with its calibration section (INTERFACES.md: per parameter,
    identifiable and σ)."""
    model = res.model
    model.extra = dict(model.extra)
    model.extra['calibration'] = {
        'method': 'point-link',
        'configurations': int(res.used.sum()),
        'rejected': [int(i) for i in np.nonzero(~res.used)[0]],
        'fixed_point': [float(v) for v in res.point],
        'spread_nominal_m': res.nominal_spread,
        'spread_calibrated_m': res.spread,
        'holdout_rms_m': None if math.isnan(res.holdout) else res.holdout,
        'condition': res.condition,
        'parameters': {n: {'identifiable': bool(res.identifiable[i]),
                           'sigma': None if math.isnan(res.sigma[i]) else float(res.sigma[i])}
                       for i, n in enumerate(res.names)},
    }
    return model
