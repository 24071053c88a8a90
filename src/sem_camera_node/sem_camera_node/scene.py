"""3-D scenes of the simulated SEM: objects with geometry, material and surface texture.

Frames: the SEM frame has its origin at the objective pole piece on the optical axis, z along
the beam (away from the lens, so z is the working distance at which a point is in focus), x
along the image columns and y along the image rows. An object is attached either to the SEM
frame (``attach: sem``) or to the robot's tool centre point (``attach: tcp``), with a pose in
that frame. Scenes are YAML files in ``config/scenes/`` (SI units throughout).

Object shapes, each in its own local frame:
- ``sphere`` (``radius``), centred on the origin;
- ``box`` (``size`` [x, y, z]), centred on the origin;
- ``plane``: the plane z = 0, material on the +z side, seen from −z; optional ``extent``
  [x, y] and a ``pattern`` that raises or lowers parts of it and changes their material:
  ``grid`` (discs or squares), ``steps`` (rectangular regions at depths) and ``particles``
  (random islands of given height); a pattern with a ``tile`` [x, y] is drawn over that
  size and repeated across the plane (particles straddling the tile's edges wrap round).
Every ray is cast along the beam; the first surface hit gives per pixel the depth, the surface
normal, the material and the texture coordinates that the renderer turns into an image.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from sem_core.transforms import Pose

__all__ = ['Hit', 'Material', 'Scene', 'SceneError', 'SceneObject', 'load_scene', 'scene_names']

EPS = 1e-12


class SceneError(ValueError):
    """A scene file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Material:
    name: str
    yield_: float                 # detected-signal yield per primary at normal incidence
    secant_exponent: float = 1.0  # yield ∝ sec(tilt)^n
    texture_amplitude: float = 0.15
    edge_gain: float = 0.8        # extra yield at edges (interaction volume meets a surface)


# Relative secondary-electron yields at a few kV: gold well above silicon and aluminium.
MATERIALS = {
    'gold': Material('gold', 0.95, 1.1, 0.12, 0.5),
    'silicon': Material('silicon', 0.42, 1.0, 0.10, 0.6),
    'aluminium': Material('aluminium', 0.45, 1.0, 0.20, 1.2),
    'carbon': Material('carbon', 0.22, 1.0, 0.25, 0.4),
    'steel': Material('steel', 0.55, 1.0, 0.20, 0.5),
}


def periodic_warp(img: np.ndarray, m: np.ndarray, shape: tuple[int, int], interp: int,
                  tiles: dict) -> np.ndarray:
    """``cv2.warpAffine`` (inverse map ``m``, output ``shape``) of a periodic image: what
    ``BORDER_WRAP`` gives, faster. OpenCV's wrapping border is ~15× slower than a constant
    one (4.2 against 0.24 ms for 546² from 1024², one core), so the map is moved by whole
    periods to read from the first one, and where it reads more than the image holds, from
    a 2 × 2 tiling of it (made once, kept in ``tiles``); only a reach beyond that wraps."""
    h, w = shape
    cx = m[0, 0] * np.array([0, w - 1, 0, w - 1]) + m[0, 1] * np.array([0, 0, h - 1, h - 1])
    cy = m[1, 0] * np.array([0, w - 1, 0, w - 1]) + m[1, 1] * np.array([0, 0, h - 1, h - 1])
    ny, nx = img.shape[:2]
    x0, y0 = float(cx.min() + m[0, 2]), float(cy.min() + m[1, 2])
    m = m.copy()
    m[0, 2] -= math.floor(x0 / nx) * nx
    m[1, 2] -= math.floor(y0 / ny) * ny
    need_x = float(m[0, 2] + cx.max()) + 2.0          # the last column read, and its right
    need_y = float(m[1, 2] + cy.max()) + 2.0
    src = img
    if need_x >= nx or need_y >= ny:
        if '2x2' not in tiles:
            tiles['2x2'] = np.tile(img, (2, 2))
        src = tiles['2x2']
    border = cv2.BORDER_CONSTANT if need_x < src.shape[1] and need_y < src.shape[0] \
        else cv2.BORDER_WRAP
    return cv2.warpAffine(src, m, (w, h), flags=interp | cv2.WARP_INVERSE_MAP,
                          borderMode=border)


@dataclass
class Hit:
    """First-surface hits of one object over a pixel window (arrays of the window's shape)."""

    mask: np.ndarray             # bool: the ray hits this object
    dz: np.ndarray               # float32 depth of the hit minus the caller's z_ref [m]
    cos_tilt: np.ndarray         # float32 |cos| of the angle between normal and beam
    tex: np.ndarray              # float32 texture value in [-1, 1]
    material: np.ndarray | None  # per-pixel index into the object's materials (None: the first)


class Texture:
    """A tileable fractal (1/f) noise image with a mip pyramid, sampled in metres."""

    SIZE = 1024

    def __init__(self, seed: int, period: float):
        rng = np.random.default_rng(seed)
        n = self.SIZE
        white = rng.standard_normal((n, n))
        f = np.fft.fftfreq(n)
        fr = np.sqrt(f[None, :] ** 2 + f[:, None] ** 2)
        fr[0, 0] = 1.0
        spectrum = np.fft.fft2(white) / fr ** 0.35 * np.exp(-(fr / 0.3) ** 2)
        spectrum[0, 0] = 0.0
        img = np.real(np.fft.ifft2(spectrum))
        img /= 3.0 * img.std()
        self.levels: list[np.ndarray] = [np.clip(img, -1, 1).astype(np.float32)]
        while self.levels[-1].shape[0] > 8:
            self.levels.append(cv2.pyrDown(self.levels[-1], borderType=cv2.BORDER_WRAP))
        self.texel = period / n   # metres per texel at level 0
        self._tiles: dict[int, dict] = {}   # per level, its 2 × 2 tiling once a warp needs it

    def sample(self, a: np.ndarray, b: np.ndarray, footprint: float) -> np.ndarray:
        """Texture at surface coordinates (a, b) [m], filtered for a pixel of ``footprint`` m."""
        level = int(np.clip(math.floor(math.log2(max(footprint / self.texel, 1.0))), 0,
                            len(self.levels) - 1))
        img = self.levels[level]
        scale = 1.0 / (self.texel * 2 ** level)
        mx = a * np.float32(scale)
        my = b * np.float32(scale)
        return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)

    def warp(self, pa, pb, shape, footprint: float) -> np.ndarray:
        """Texture where surface coordinates are affine in pixel indices (j, i):
        a = pa[0] + pa[1]·j + pa[2]·i, b likewise."""
        level = int(np.clip(math.floor(math.log2(max(footprint / self.texel, 1.0))), 0,
                            len(self.levels) - 1))
        img = self.levels[level]
        scale = 1.0 / (self.texel * 2 ** level)
        n = img.shape[0]
        m = np.array([[pa[1], pa[2], pa[0] % (n / scale)],
                      [pb[1], pb[2], pb[0] % (n / scale)]]) * scale
        return periodic_warp(img, m, shape, cv2.INTER_LINEAR, self._tiles.setdefault(level, {}))


@dataclass
class Pattern:
    """Height [m] (toward the beam) and material index maps over a plane's extent."""

    height: np.ndarray     # float32
    material: np.ndarray   # uint8
    origin: tuple[float, float]
    resolution: float      # m per map cell

    sloped: bool = False   # rounded features: normals from the height gradient
    wrap: bool = False     # repeated beyond its extent (a tile) instead of edge-replicated
    _tiles: dict = field(default_factory=dict, repr=False, compare=False)  # periodic_warp's

    def warp(self, pa, pb, shape):
        """Height, material and (if sloped) height gradient where the plane coordinates
        are affine in pixel indices (see Texture.warp)."""
        r = self.resolution
        m = np.array([[pa[1] / r, pa[2] / r, (pa[0] - self.origin[0]) / r - 0.5],
                      [pb[1] / r, pb[2] / r, (pb[0] - self.origin[1]) / r - 0.5]])
        size = (shape[1], shape[0])

        def warp(img, interp, name):
            if self.wrap:
                return periodic_warp(img, m, shape, interp, self._tiles.setdefault(name, {}))
            return cv2.warpAffine(img, m, size, flags=interp | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE)

        h = warp(self.height, cv2.INTER_LINEAR, 'height')
        mat = warp(self.material, cv2.INTER_NEAREST, 'material')
        if not self.sloped:
            return h, mat, None, None
        gy, gx = self._grad
        return h, mat, warp(gx, cv2.INTER_LINEAR, 'gx'), warp(gy, cv2.INTER_LINEAR, 'gy')

    def __post_init__(self):
        if self.sloped:
            pad = 4 if self.wrap else 0                  # a tile's gradient wraps round too
            height = np.pad(self.height, pad, mode='wrap') if pad else self.height
            smooth = cv2.GaussianBlur(height, (0, 0), 1.0)
            gy, gx = np.gradient(smooth / self.resolution)
            if pad:
                gy, gx = gy[pad:-pad, pad:-pad], gx[pad:-pad, pad:-pad]
            # Steep walls are not seen from above; cap slopes to keep normals sane.
            self._grad = (np.clip(gy, -3, 3).astype(np.float32),
                          np.clip(gx, -3, 3).astype(np.float32))


@dataclass
class SceneObject:
    name: str
    shape: str
    attach: str                      # 'sem' or 'tcp'
    pose: Pose                       # in the attach frame
    materials: list[Material]
    texture: Texture
    size: np.ndarray = field(default_factory=lambda: np.zeros(3))   # box size / sphere radius
    extent: tuple[float, float] | None = None                         # plane extent
    pattern: Pattern | None = None

    def silhouette(self, T: Pose) -> tuple[float, float, float, float] | None:
        """(x0, x1, y0, y1) in the SEM frame that holds the object's projection (None: all)."""
        if self.shape == 'box':
            half = self.size / 2
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                                for sz in (-1, 1)]) * half
            pts = T.apply(corners)
            return pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()
        r = self.bounding_radius()
        if not math.isfinite(r):
            return None
        return T.p[0] - r, T.p[0] + r, T.p[1] - r, T.p[1] + r

    def bounding_radius(self) -> float:
        if self.shape == 'sphere':
            return float(self.size[0])
        if self.shape == 'box':
            return float(np.linalg.norm(self.size) / 2)
        if self.extent is None:
            return math.inf
        return float(np.hypot(*self.extent) / 2)

    # -- ray casting --------------------------------------------------------------------
    # Rays run along +z of the SEM frame through (x, y) = (xs[j], ys[i]) for the pixel
    # window's columns j and rows i (xs, ys: evenly spaced 1-D float64 arrays), so every
    # quantity affine in (x, y) is an outer sum of two vectors, and plane textures are
    # affine warps.

    def intersect(self, xs, ys, T: Pose, footprint: float, z_ref: float) -> Hit | None:
        """Hits of the window's rays with this object placed at ``T`` (SEM <- local)."""
        if self.shape == 'sphere':
            return self._sphere(xs, ys, T, footprint, z_ref)
        if self.shape == 'box':
            return self._box(xs, ys, T, footprint, z_ref)
        return self._plane(xs, ys, T, footprint, z_ref)

    @staticmethod
    def _affine(c0: float, cx: float, cy: float, xs, ys) -> np.ndarray:
        """c0 + cx·x + cy·y over the window, float32."""
        col = (c0 + cx * xs).astype(np.float32)
        row = (cy * ys).astype(np.float32)
        return row[:, None] + col[None, :]

    @staticmethod
    def _pixel_affine(c0: float, cx: float, cy: float, xs, ys) -> tuple[float, float, float]:
        """The same affine map in window pixel indices (j, i): (constant, per j, per i)."""
        dx = xs[1] - xs[0] if len(xs) > 1 else 1.0
        dy = ys[1] - ys[0] if len(ys) > 1 else 1.0
        return c0 + cx * xs[0] + cy * ys[0], cx * dx, cy * dy

    @staticmethod
    def _local_origins(T: Pose) -> list[tuple[float, float, float]]:
        """Local coordinates of the rays' points at z = 0, o' = R^T ((x, y, 0) - p), as the
        coefficients (c0, cx, cy) of an affine map in (x, y) per local axis."""
        R, p = T.R, T.p
        return [(-(R[:, i] @ p), R[0, i], R[1, i]) for i in range(3)]

    def _triplanar(self, lx, ly, lz, weights, footprint) -> np.ndarray:
        """Texture blended from three axis projections by the weights (|normal| squared)."""
        tex = np.zeros(lx.shape, np.float32)
        for axis, (a, b) in enumerate(((ly, lz), (lx, lz), (lx, ly))):
            used = weights[axis] > 1e-3
            rows = np.flatnonzero(used.any(axis=1))
            if rows.size == 0:
                continue
            cols = np.flatnonzero(used.any(axis=0))
            box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
            tex[box] += weights[axis][box] * self.texture.sample(
                a[box] + np.float32(7.3e-6 * axis), b[box], footprint)
        return tex

    def _sphere(self, xs, ys, T: Pose, footprint, z_ref) -> Hit | None:
        r = float(self.size[0])
        c = T.p
        dx = (xs - c[0]).astype(np.float32)[None, :]
        dy = (ys - c[1]).astype(np.float32)[:, None]
        dx, dy = np.broadcast_arrays(dx, dy)
        rho2 = dx * dx + dy * dy
        mask = rho2 < r * r
        if not mask.any():
            return None
        depth = np.sqrt(np.maximum(np.float32(r * r) - rho2, 0.0))   # above the centre
        dz = np.float32(c[2] - z_ref) - depth
        # Surface point in the local frame: R^T (dx, dy, -depth).
        R = T.R.astype(np.float32)
        lx = R[0, 0] * dx + R[1, 0] * dy - R[2, 0] * depth
        ly = R[0, 1] * dx + R[1, 1] * dy - R[2, 1] * depth
        lz = R[0, 2] * dx + R[1, 2] * dy - R[2, 2] * depth
        inv_r2 = np.float32(1.0 / (r * r))
        weights = (lx * lx * inv_r2, ly * ly * inv_r2, lz * lz * inv_r2)
        tex = self._triplanar(lx, ly, lz, weights, footprint)
        return Hit(mask, dz, depth / np.float32(r), tex, None)

    def _box(self, xs, ys, T: Pose, footprint, z_ref) -> Hit | None:
        """Slabs: along each local axis the ray enters and leaves the box's slab at depths
        affine in (x, y) (the rays are parallel), so the entry depth is the largest of three
        affine maps and the face it enters by is the one of that map; on that face the
        surface coordinates are affine in the pixel indices too, so its texture is one affine
        warp (``Texture.warp``) over the face's pixels."""
        d = T.R[2, :]                      # the beam direction in the local frame
        half = self.size / 2
        origin = self._local_origins(T)
        shape = (len(ys), len(xs))
        mask = np.ones(shape, bool)
        entry: list[tuple[int, tuple[float, float, float]]] = []
        t_near = np.full(shape, -np.inf, np.float32)
        t_far = np.full(shape, np.inf, np.float32)
        axis_near = np.zeros(shape, np.int8)
        for i, (c0, cx, cy) in enumerate(origin):
            if abs(d[i]) < EPS:
                mask &= np.abs(self._affine(c0, cx, cy, xs, ys)) <= half[i]
                continue
            k = 1.0 / d[i]
            s = 1.0 if d[i] > 0 else -1.0
            a = ((-s * half[i] - c0) * k, -cx * k, -cy * k)   # entry depth through the slab
            entry.append((i, a))
            lo = self._affine(*a, xs, ys)
            np.copyto(axis_near, np.int8(i), where=lo > t_near)
            np.maximum(t_near, lo, out=t_near)
            lo += np.float32(2.0 * half[i] * abs(k))         # the exit depth
            np.minimum(t_far, lo, out=t_far)
        if not entry:
            return None                    # (a beam direction of zero length)
        mask &= (t_near <= t_far) & (t_far > 0)
        if not mask.any():
            return None
        t = np.where(mask, t_near, np.float32(0.0))
        cos_face = np.abs(d).astype(np.float32)
        cos_tilt = cos_face[axis_near]
        tex = np.zeros(t.shape, np.float32)
        for i, a in entry:
            used = mask & (axis_near == i)
            rows = np.flatnonzero(used.any(axis=1))
            if rows.size == 0:
                continue
            cols = np.flatnonzero(used.any(axis=0))
            r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            # on face i the local coordinates are o_j + t·d_j with t the affine a
            face = [(origin[j][0] + d[j] * a[0], origin[j][1] + d[j] * a[1],
                     origin[j][2] + d[j] * a[2]) for j in range(3) if j != i]
            pa, pb = (self._pixel_affine(*f, xs[c0:c1], ys[r0:r1]) for f in face)
            pa = (pa[0] + 7.3e-6 * i, pa[1], pa[2])
            box = (slice(r0, r1), slice(c0, c1))
            np.copyto(tex[box], self.texture.warp(pa, pb, (r1 - r0, c1 - c0), footprint),
                      where=used[box])
        return Hit(mask, t - np.float32(z_ref), cos_tilt, tex, None)

    def _plane(self, xs, ys, T: Pose, footprint, z_ref) -> Hit | None:
        R, p = T.R, T.p
        d = R[2, :]
        if d[2] <= EPS:
            return None        # seen from behind, or edge-on
        # t(x, y) = -o'_z / d_z and the plane coordinates a, b are affine in (x, y).
        k = 1.0 / d[2]
        cz = (-(R[:, 2] @ p), R[0, 2], R[1, 2])
        ca = [-(R[:, 0] @ p), R[0, 0], R[1, 0]]
        cb = [-(R[:, 1] @ p), R[0, 1], R[1, 1]]
        ct = [-c * k for c in cz]
        for coef, di in ((ca, d[0]), (cb, d[1])):
            for j in range(3):
                coef[j] += ct[j] * di
        t = self._affine(ct[0] - z_ref, ct[1], ct[2], xs, ys)
        mask = t > np.float32(-z_ref)
        shape = t.shape
        pa = self._pixel_affine(ca[0], ca[1], ca[2], xs, ys)
        pb = self._pixel_affine(cb[0], cb[1], cb[2], xs, ys)
        if self.extent is not None:
            a = self._affine(ca[0], ca[1], ca[2], xs, ys)
            b = self._affine(cb[0], cb[1], cb[2], xs, ys)
            mask &= (np.abs(a) <= self.extent[0] / 2) & (np.abs(b) <= self.extent[1] / 2)
        if not mask.any():
            return None
        material = None
        if self.pattern is not None:
            h, material, hx, hy = self.pattern.warp(pa, pb, shape)
            t = t - h * np.float32(k)
            if hx is None:
                cos_tilt = np.full(shape, np.float32(d[2]), np.float32)
            else:
                # Normal of the raised surface z_local = -h(a, b), local frame:
                # (-h_a, -h_b, -1)/norm; its cosine with the beam is n_local · d.
                norm = np.sqrt(hx * hx + hy * hy + 1.0)
                cos_tilt = np.abs(hx * np.float32(d[0]) + hy * np.float32(d[1])
                                  + np.float32(d[2])) / norm
        else:
            cos_tilt = np.full(shape, np.float32(d[2]), np.float32)
        tex = self.texture.warp(pa, pb, shape, footprint)
        return Hit(mask, t, cos_tilt, tex, material)


@dataclass
class Scene:
    name: str
    description: str
    objects: list[SceneObject]
    default_tcp_pose: Pose          # TCP in the SEM frame when no /sim/tcp_pose arrives
    reference: str                  # 'tcp' or the name of an object: the truth point

    @property
    def has_tcp_objects(self) -> bool:
        return any(o.attach == 'tcp' for o in self.objects)


def scene_names(directory: Path) -> list[str]:
    return sorted(p.stem for p in Path(directory).glob('*.yaml'))


_ARG = re.compile(r'\$\{(\w+):([^}]*)\}')


def load_scene(path: Path, args: dict[str, str] | None = None) -> Scene:
    """Load a scene file; ``${name:default}`` in it takes ``args[name]`` or the default."""
    path = Path(path)
    args = dict(args or {})
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f'{path}: {exc}') from None
    known = {name for name, _ in _ARG.findall(text)}
    unknown = set(args) - known
    if unknown:
        raise SceneError(f'{path.name} takes no argument {", ".join(sorted(unknown))}'
                         f' (it takes: {", ".join(sorted(known)) or "none"})')
    text = _ARG.sub(lambda m: str(args.get(m.group(1), m.group(2))), text)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SceneError(f'{path}: {exc}') from None
    try:
        return _build_scene(doc, path)
    except (KeyError, TypeError, ValueError) as exc:
        raise SceneError(f'{path}: {exc}') from None


def _pose(d: dict | None) -> Pose:
    d = d or {}
    return Pose.from_xyz_rpy(_vec(d.get('xyz', [0, 0, 0]), 3, 'xyz'),
                             _vec(d.get('rpy', [0, 0, 0]), 3, 'rpy'))


def _vec(v, n: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f'{name} must be {n} finite numbers, got {v!r}')
    return a


def _material(name: str, overrides: dict) -> Material:
    if name not in MATERIALS:
        raise ValueError(f'unknown material {name!r}; known: {", ".join(MATERIALS)}')
    m = MATERIALS[name]
    if name in overrides:
        m = Material(**{**m.__dict__, **overrides[name], 'name': name})
    return m


def _build_scene(doc: dict, path: Path) -> Scene:
    overrides = {k: {('yield_' if kk == 'yield' else kk): vv for kk, vv in v.items()}
                 for k, v in (doc.get('materials') or {}).items()}
    objects = []
    for k, od in enumerate(doc['objects']):
        shape = od['shape']
        if shape not in ('sphere', 'box', 'plane'):
            raise ValueError(f'object {od.get("name", k)}: unknown shape {shape!r}')
        attach = od.get('attach', 'sem')
        if attach not in ('sem', 'tcp'):
            raise ValueError(f'object {od.get("name", k)}: attach must be sem or tcp')
        mats = [_material(od.get('material', 'silicon'), overrides)]
        tex = od.get('texture', {})
        texture = Texture(int(tex.get('seed', 11 + k)), float(tex.get('period', 20e-6)))
        if 'amplitude' in tex:
            mats[0] = Material(**{**mats[0].__dict__, 'texture_amplitude': float(tex['amplitude'])})
        obj = SceneObject(od.get('name', f'{shape}{k}'), shape, attach, _pose(od.get('pose')),
                          mats, texture)
        if shape == 'sphere':
            obj.size = np.array([float(od['radius'])] * 3)
        elif shape == 'box':
            obj.size = _vec(od['size'], 3, 'size')
        else:
            if 'extent' in od:
                ext = _vec(od['extent'], 2, 'extent')
                obj.extent = (float(ext[0]), float(ext[1]))
            if 'pattern' in od:
                obj.pattern, extra = _build_pattern(od['pattern'], obj.extent, overrides)
                obj.materials.extend(extra)
        objects.append(obj)
    reference = doc.get('reference', 'tcp')
    if reference != 'tcp' and reference not in {o.name for o in objects}:
        raise ValueError(f'reference {reference!r} is neither tcp nor an object name')
    return Scene(doc.get('name', path.stem), doc.get('description', ''), objects,
                 _pose(doc.get('default_tcp_pose')), reference)


def _build_pattern(pd: dict, extent, overrides) -> tuple[Pattern, list[Material]]:
    kind = pd['type']
    tile = _vec(pd['tile'], 2, 'tile') if 'tile' in pd else None
    extent = tile if tile is not None else extent
    if extent is None:
        raise ValueError(f'a {kind} pattern needs the plane extent or a tile')
    res = float(pd.get('resolution', 0.0)) or max(extent) / 2048
    nx, ny = round(extent[0] / res), round(extent[1] / res)
    if nx * ny > 4096 * 4096:
        raise ValueError('pattern too fine for its extent (at most 4096² cells)')
    a = (np.arange(nx) + 0.5) * res - extent[0] / 2
    b = (np.arange(ny) + 0.5) * res - extent[1] / 2
    A, B = np.meshgrid(a, b)
    height = np.zeros((ny, nx), np.float32)
    material = np.zeros((ny, nx), np.uint8)
    extra: list[Material] = []
    if kind == 'grid':
        extra.append(_material(pd.get('material', 'gold'), overrides))
        pitch = float(pd['pitch'])
        rows, cols = int(pd['rows']), int(pd['cols'])
        ca = (np.arange(cols) - (cols - 1) / 2) * pitch
        cb = (np.arange(rows) - (rows - 1) / 2) * pitch
        ia = np.clip(np.rint(A / pitch + (cols - 1) / 2), 0, cols - 1).astype(int)
        ib = np.clip(np.rint(B / pitch + (rows - 1) / 2), 0, rows - 1).astype(int)
        da, db = A - ca[ia], B - cb[ib]
        if pd.get('kind', 'circles') == 'circles':
            inside = da ** 2 + db ** 2 <= (float(pd['diameter']) / 2) ** 2
        else:
            half = float(pd['size']) / 2
            inside = (np.abs(da) <= half) & (np.abs(db) <= half)
        height[inside] = float(pd.get('height', 50e-9))
        material[inside] = 1
    elif kind == 'steps':
        for region in pd['regions']:
            a0, b0, a1, b1 = _vec(region['rect'], 4, 'rect')
            sel = (a0 <= A) & (a1 > A) & (b0 <= B) & (b1 > B)
            height[sel] = -float(region['depth'])
    elif kind == 'particles':
        extra.append(_material(pd.get('material', 'gold'), overrides))
        rng = np.random.default_rng(int(pd.get('seed', 5)))
        h = float(pd['height'])
        rmin, rmax = float(pd['radius_min']), float(pd['radius_max'])
        for _ in range(int(pd['count'])):
            ca, cb = rng.uniform(-extent[0] / 2, extent[0] / 2), rng.uniform(-extent[1] / 2,
                                                                            extent[1] / 2)
            r = rng.uniform(rmin, rmax)
            elong = rng.uniform(0.6, 1.0)
            ang = rng.uniform(0, np.pi)
            # Only the cells around this particle (and, in a tile, its wrapped copies).
            shifts = [(0.0, 0.0)] if tile is None else [
                (sa * extent[0], sb * extent[1]) for sa in (-1, 0, 1) for sb in (-1, 0, 1)]
            for oa, ob in shifts:
                pa_, pb_ = ca + oa, cb + ob
                i0, i1 = np.searchsorted(b, [pb_ - r, pb_ + r])
                j0, j1 = np.searchsorted(a, [pa_ - r, pa_ + r])
                if i0 >= i1 or j0 >= j1:
                    continue
                da = A[i0:i1, j0:j1] - pa_
                db = B[i0:i1, j0:j1] - pb_
                ua = da * np.cos(ang) + db * np.sin(ang)
                ub = -da * np.sin(ang) + db * np.cos(ang)
                rho = np.sqrt(ua ** 2 + (ub / elong) ** 2) / r
                cap = np.clip((1.0 - rho) / 0.25, 0.0, 1.0)   # flat top, rounded rim
                sel = cap > 0
                hw = height[i0:i1, j0:j1]
                hw[sel] = np.maximum(hw[sel], h * np.sin(cap[sel] * np.pi / 2))
                material[i0:i1, j0:j1][sel] = 1
    else:
        raise ValueError(f'unknown pattern type {kind!r} (grid, steps, particles)')
    return (Pattern(height, material, (-extent[0] / 2, -extent[1] / 2), res,
                    sloped=kind == 'particles', wrap=tile is not None), extra)
