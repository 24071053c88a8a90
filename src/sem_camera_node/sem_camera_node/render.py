"""SEM image formation: projection, signal, depth-dependent defocus, shot noise, detector.

1. Projection: parallel rays along the beam through every pixel (with the frame's image shift
   and per-line scan jitter); the first surface hit gives depth, normal, material, texture.
2. Signal: detected-electron yield per primary = material yield × sec(tilt)^n (secant law)
   × (1 + texture) × (1 + edge gain where the interaction volume meets an edge).
3. Defocus: every pixel is blurred by a Gaussian beam spot whose σ follows its own depth,
   σ² = (probe/4)² + (θ|z − focal plane| / 2)², θ = A / 2W: each pixel spreads as the sum of
   the two blur levels (σ √2 apart) around its own σ, in the proportion that keeps σ², so
   the image changes continuously with the focus; depth bands fixed by the geometry occlude
   one another (large σ on blocks of pixels).
4. Noise: detected electrons are Poisson with mean n · collection · signal, n = I τ / e
   (exact draws where the mean is below 20, the matching normal law above).
5. Detector: grey = full scale × (brightness + contrast × detected / (n · collection)),
   clipped, 8 or 16 bit. The video chain averages over the dwell, so the mean grey level does
   not depend on dwell time or current while the noise does (SNR ∝ √(I τ)).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.special import ndtri

from sem_camera_node.scene import Scene
from sem_core.optics import semi_angle
from sem_core.transforms import Pose

__all__ = ['Frame', 'Renderer', 'View']

BACKGROUND_YIELD = 0.02       # nothing hit: the chamber far below
BACKGROUND_DEPTH = 0.05       # m: depth given to rays that hit nothing (far below)
NO_LEVEL = np.int8(-2)        # blur level of pixels outside a depth band's coverage
BAND_BLOCK = 8                # px: blocks whose band extremes locate each depth band
FILL_SIGMA_BLOCKS = math.sqrt(3.0) / 2.0   # the hole-fill's σ on 2 × 2 blocks (2 px in all)
GAUSSIAN_FULL = 3.0           # px: Gaussians up to this σ at full resolution (the blur
                              # levels 2 and 2.8 px too: a block level's kernel is not quite
                              # Gaussian, a kink in the Brenner curve of 2.7 % at σ = 2 px)
SECANT_CAP = 3.0             # largest sec(tilt) of the yield (grazing incidence)
EXACT_POISSON_BELOW = 20.0    # mean detected electrons under which draws are exact
# Standard-normal quantiles of 65536 equiprobable bins: a normal draw from two random bytes.
_NORMAL_LUT = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)


@dataclass
class View:
    """Everything the column contributes to one frame (SI units)."""

    width: int
    height: int
    pixel_size: float
    focus_z: float                   # effective focal plane [m] (the lens' real WD)
    working_distance: float          # for the beam semi-angle [m]
    aperture: float
    probe_diameter: float
    primaries: float                 # primary electrons per pixel, I τ / e
    collection: float = 0.5
    brightness: float = 0.1
    contrast: float = 0.2
    bits: int = 8
    shift: tuple[float, float] = (0.0, 0.0)   # image shift (drift) [m]
    line_jitter: np.ndarray | None = None     # per-row x offset [m]
    frames: dict[str, Pose] = field(default_factory=lambda: {'sem': Pose.identity()})
    edge_width: float = 0.5e-6       # decay length of the edge effect [m]
    noise: bool = True
    blur: bool = True
    semi_angle: float | None = None   # light/beam cone half angle [rad] (None: atan(A/2W))
    gaussian_noise: float | None = None  # grey-level σ of a camera's noise (None: Poisson)
    want_depth: bool = False          # also return the per-pixel depth map
    # residual astigmatism (column + stigmators) [m of focal difference] (a0, a1): at a
    # defocus Δz behind the focal plane the spot's σ² along x is s0² + (θ/2)²(Δz + a0)²,
    # along y s0² + (θ/2)²(Δz − a0)² (the x extent vanishes a0 nearer the lens, the y extent
    # a0 farther); a1 the same along the diagonals (45°, 135°)
    astigmatism: tuple[float, float] = (0.0, 0.0)


@dataclass
class Frame:
    image: np.ndarray      # uint8 or uint16
    depth: np.ndarray | None   # depth of the first surface per pixel [m] (inf: none)
    signal: np.ndarray     # float32 blurred yield before noise
    timings: dict[str, float]


@dataclass
class _GBuffer:
    """First-surface buffers over the frame plus ``margin`` pixels on each side."""

    key: tuple
    margin: int
    z_ref: float
    dz: np.ndarray
    cos_tilt: np.ndarray
    tex: np.ndarray
    ident: np.ndarray       # global material id (0: nothing hit)
    owner: np.ndarray       # object index + 1 (edges between objects)
    yld: np.ndarray | None

    def copy(self) -> _GBuffer:
        return _GBuffer(self.key, self.margin, self.z_ref, self.dz.copy(), self.cos_tilt.copy(),
                        self.tex.copy(), self.ident.copy(), self.owner.copy(),
                        None if self.yld is None else self.yld.copy())


class Renderer:
    def __init__(self, scene: Scene, seed: int = 0):
        self.scene = scene
        self.rng = np.random.default_rng(seed)
        self._static: _GBuffer | None = None
        self._held: tuple | None = None       # (static buffer, held poses, their buffer)
        # One material table for the scene; id 0 is the chamber background.
        rows = [[BACKGROUND_YIELD, 1.0, 0.0, 0.0]]
        self._offsets = []
        for obj in scene.objects:
            self._offsets.append(len(rows))
            rows += [[m.yield_, m.secant_exponent, m.texture_amplitude, m.edge_gain]
                     for m in obj.materials]
        if len(rows) > 255:
            raise ValueError('too many materials in one scene (at most 254)')
        self._table = np.array(rows, np.float32)

    # -- public -----------------------------------------------------------------------

    def render(self, view: View) -> Frame:
        t0 = time.perf_counter()
        g = self._gbuffer(view)
        t1 = time.perf_counter()
        assert g.yld is not None                    # _gbuffer fills it
        signal = self._defocus(g.yld, g.dz, view, g.z_ref, g.owner) if view.blur else g.yld
        signal = self._scan_shift(signal, view, g.margin, cv2.INTER_LINEAR)
        t2 = time.perf_counter()
        image = self._detect(signal, view)
        t3 = time.perf_counter()
        depth = None
        if view.want_depth:
            dz = self._scan_shift(g.dz, view, g.margin, cv2.INTER_NEAREST)
            ident = self._scan_shift(g.ident, view, g.margin, cv2.INTER_NEAREST)
            depth = np.where(ident > 0, dz.astype(np.float64) + g.z_ref, np.inf)
        return Frame(image, depth, signal,
                     {'projection': t1 - t0, 'blur': t2 - t1, 'noise': t3 - t2})

    def surface_depth(self, x: float, y: float, frames: dict[str, Pose]) -> float:
        """Depth of the first surface on the ray through SEM point (x, y) (inf: none)."""
        xs, ys = np.array([x]), np.array([y])
        best = math.inf
        for obj in self.scene.objects:
            T = frames[obj.attach] @ obj.pose
            hit = obj.intersect(xs, ys, T, 1e-9, T.p[2])
            if hit is not None and hit.mask[0, 0]:
                best = min(best, float(hit.dz[0, 0]) + T.p[2])
        return best

    # -- 1 and 2: projection and signal ------------------------------------------------

    def _gbuffer(self, v: View) -> _GBuffer:
        """Depth and yield of the first surfaces, over the frame plus a margin, unshifted.

        Objects fixed in the SEM frame are ray-cast once per view geometry and cached; the
        robot-held ones are cast every frame inside their own window and merged in.
        """
        px = v.pixel_size
        need = (max(abs(v.shift[0]), abs(v.shift[1]))
                + (0.0 if v.line_jitter is None else float(np.max(np.abs(v.line_jitter)))))
        margin = 8 + int(math.ceil(need / px))
        key = (v.width, v.height, px, v.edge_width)
        st = self._static
        if st is None or st.key != key or st.margin < margin:
            st = self._static = self._cast(v, margin + 8, [o for o in self.scene.objects
                                                          if o.attach == 'sem'], None, key)
        dynamic = [o for o in self.scene.objects if o.attach != 'sem']
        if not dynamic:
            return st
        # The robot-held objects are cast again only when they moved (or the view changed).
        poses = tuple(np.concatenate([v.frames[a].R.ravel(), v.frames[a].p])
                      for a in sorted({o.attach for o in dynamic}))
        last = self._held
        if last is not None and last[0] is st and all(
                np.array_equal(a, b) for a, b in zip(last[1], poses, strict=True)):
            return last[2]
        g = self._cast(v, st.margin, dynamic, st, key)
        self._held = (st, poses, g)
        return g

    def _cast(self, v: View, margin: int, objects, base: _GBuffer | None, key) -> _GBuffer:
        px = v.pixel_size
        h, w = v.height + 2 * margin, v.width + 2 * margin
        cx, cy = (w - 1) / 2, (h - 1) / 2
        xs = (np.arange(w) - cx) * px
        ys = (np.arange(h) - cy) * px
        if base is None:
            z_ref = float(v.focus_z)
            g = _GBuffer(key, margin, z_ref, np.full((h, w), BACKGROUND_DEPTH, np.float32),
                         np.ones((h, w), np.float32), np.zeros((h, w), np.float32),
                         np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8), None)
        else:
            g = base.copy()
        dirty = []
        for obj in objects:
            k = self.scene.objects.index(obj)
            T = v.frames[obj.attach] @ obj.pose
            win = self._window(obj, T, px, w, h, cx, cy)
            if win is None:
                continue
            rs, cs = win
            hit = obj.intersect(xs[cs], ys[rs], T, px, g.z_ref)
            if hit is None:
                continue
            zwin = g.dz[rs, cs]
            closer = hit.mask & (hit.dz < zwin)
            if not closer.any():
                continue
            np.copyto(zwin, hit.dz, where=closer)
            np.copyto(g.cos_tilt[rs, cs], hit.cos_tilt, where=closer)
            np.copyto(g.tex[rs, cs], hit.tex, where=closer)
            b = self._offsets[k]
            mat = b if hit.material is None else hit.material + np.uint8(b)
            np.copyto(g.ident[rs, cs], mat, where=closer)
            np.copyto(g.owner[rs, cs], np.uint8(k + 1), where=closer)
            dirty.append(win)
        if base is None:
            g.yld = self._yield(g, (slice(0, h), slice(0, w)), v)
            return g
        # Recompute the yield where robot-held objects landed (their edges reach a bit out).
        pad = int(math.ceil(6 * max(v.edge_width / px, 0.5))) + 2
        assert g.yld is not None                    # a copy of the cached buffer's
        for rs, cs in dirty:
            r0, r1 = max(rs.start - pad, 0), min(rs.stop + pad, h)
            c0, c1 = max(cs.start - pad, 0), min(cs.stop + pad, w)
            region = (slice(r0, r1), slice(c0, c1))
            g.yld[region] = self._yield(g, region, v)
        return g

    def _yield(self, g: _GBuffer, region, v: View) -> np.ndarray:
        t = self._table
        ident = g.ident[region]
        # yield · sec^n = yield · exp(-n · ln cos); at grazing incidence the escape volume
        # saturates, so the secant is capped at SECANT_CAP.
        # (OpenCV's exp and log: 3-5× numpy's on float32 here, to ~1e-7 relative)
        log_cos = cv2.log(np.maximum(g.cos_tilt[region], np.float32(1.0 / SECANT_CAP)))
        yld = t[:, 0].take(ident) * cv2.exp(-t[:, 1].take(ident) * log_cos)
        yld *= 1.0 + t[:, 2].take(ident) * g.tex[region]
        edges = self._edge_map(ident, g.owner[region], g.dz[region], v)
        if edges is not None:
            yld *= 1.0 + t[:, 3].take(ident) * edges
        return np.maximum(yld, np.float32(0.0))

    @staticmethod
    def _window(obj, T: Pose, px: float, w: int, h: int, cx: float, cy: float):
        sil = obj.silhouette(T)
        if sil is None:
            return slice(0, h), slice(0, w)
        x0, x1, y0, y1 = sil
        u0 = max(math.floor(x0 / px + cx) - 1, 0)
        u1 = min(math.ceil(x1 / px + cx) + 2, w)
        v0 = max(math.floor(y0 / px + cy) - 1, 0)
        v1 = min(math.ceil(y1 / px + cy) + 2, h)
        if u0 >= u1 or v0 >= v1:
            return None
        return slice(v0, v1), slice(u0, u1)

    @staticmethod
    def _scan_shift(img: np.ndarray, v: View, margin: int, interpolation: int) -> np.ndarray:
        """Crop the margin, moving the image by the drift and each line by its jitter."""
        px = v.pixel_size
        du = np.full(v.height, v.shift[0] / px)
        if v.line_jitter is not None:
            du = du + np.asarray(v.line_jitter) / px
        dv = v.shift[1] / px
        if not np.any(du) and dv == 0.0:
            return img[margin:margin + v.height, margin:margin + v.width]
        map_x = (np.arange(v.width, dtype=np.float32)[None, :] + np.float32(margin)
                 - du.astype(np.float32)[:, None])
        map_y = np.broadcast_to((np.arange(v.height, dtype=np.float32) + np.float32(margin - dv)
                                 )[:, None], (v.height, v.width)).astype(np.float32)
        return cv2.remap(img, map_x, map_y, interpolation, borderMode=cv2.BORDER_REPLICATE)

    @staticmethod
    def _edge_map(ident, owner, dz, v: View) -> np.ndarray | None:
        """exp(−distance to the nearest edge / edge width): material, object or depth jumps."""
        jump = np.float32(3.0 * v.pixel_size)
        zf = dz
        key = ident.astype(np.int16) * 256 + owner
        ex = (np.abs(zf[:, 1:] - zf[:, :-1]) > jump) | (key[:, 1:] != key[:, :-1])
        ey = (np.abs(zf[1:, :] - zf[:-1, :]) > jump) | (key[1:, :] != key[:-1, :])
        if not (ex.any() or ey.any()):
            return None
        clear = np.full(ident.shape, 255, np.uint8)
        clear[:, 1:][ex] = 0
        clear[:, :-1][ex] = 0
        clear[1:, :][ey] = 0
        clear[:-1, :][ey] = 0
        dist = cv2.distanceTransform(clear, cv2.DIST_L2, 3)
        width_px = max(v.edge_width / v.pixel_size, 0.5)
        return cv2.exp(dist * np.float32(-1.0 / width_px))

    # -- 3: depth-dependent defocus ----------------------------------------------------

    def _defocus(self, yld: np.ndarray, dz: np.ndarray, v: View, z_ref: float,
                 owner: np.ndarray | None = None) -> np.ndarray:
        """Each surface spreads by the beam spot at its own depth; nearer surfaces occlude.

        Occlusion: the pixels are grouped in depth bands (absolute depth, fixed for the
        geometry: a band is ``px/θ`` deep, rounded to a power of two metres, so the spot σ
        changes by at most about half a pixel across it). Far to near, a band's colour is
        hole-filled where nearer bands hide it, spread with its coverage (the band and
        everything nearer), and laid over what lies behind it with that spread coverage as
        alpha: an in-focus edge stays sharp over a blurred background, and a defocused edge
        spreads over what lies behind it, as the converging beam does. An object thinner than
        a band (``owner``: its pixels) lies wholly in the nearest band it reaches
        (``_thin_objects``): a surface does not hide itself.

        Blur, inside a band: each pixel spreads its colour and coverage (premultiplied) by
        its own spot, as the sum of the two blur levels around its σ (σ_0 = 0, σ_k² =
        0.25·2^(k−1) px²) in the proportion that keeps its second moment, σ². The shares
        are continuous in the working distance and the bands do not depend on it, so the
        image changes continuously as the focus moves (no level steps).
        """
        h, w = yld.shape
        theta = v.semi_angle if v.semi_angle is not None else \
            semi_angle(v.aperture, v.working_distance)
        a4 = np.float32(4.0 * (v.probe_diameter / 4.0 / v.pixel_size) ** 2)
        b4 = np.float32(4.0 * (theta / 2.0 / v.pixel_size) ** 2)
        astig = math.hypot(*v.astigmatism)
        off = dz - np.float32(v.focus_z - z_ref)
        s4 = off * off
        s4 *= b4
        s4 += a4 + b4 * np.float32(astig * astig)   # (2σ)² in px² (round part, below)
        lo, frac = _levels(s4)
        depth = v.pixel_size / max(theta, 1e-12)
        band = self._bands(dz, z_ref, depth)
        if owner is not None:
            band = self._thin_objects(band, dz, owner, depth)
        bmin, bmax = _block_extremes(band.astype(np.float32), BAND_BLOCK)
        one = np.float32(1.0)
        out = None
        for b in _present(band, bmin, bmax, BAND_BLOCK):
            m = (bmin <= b) & (bmax >= b)                # blocks that may hold the band
            rows = np.flatnonzero(m.any(axis=1))
            cols = np.flatnonzero(m.any(axis=0))
            r0, r1 = rows[0] * BAND_BLOCK, min((rows[-1] + 1) * BAND_BLOCK, h)
            c0, c1 = cols[0] * BAND_BLOCK, min((cols[-1] + 1) * BAND_BLOCK, w)
            mine = band[r0:r1, c0:c1] == b
            n_own = int(np.count_nonzero(mine))
            top = int((lo[r0:r1, c0:c1] * mine).max()) + 1
            line = None
            if astig > 0.0:
                # Astigmatism: the spot's covariance is [s0² + (θ/2)²(Δz² + |a|²)]·I +
                # (θ/2)²·2Δz·A, A = [[a0, a1], [a1, −a0]]. Its anisotropic part is taken at
                # the band's mean defocus: a line blur of variance (θ/px)²·|Δz̄|·|a| along
                # A's major axis (Δz̄ > 0: behind the focal plane) or minor axis, the same
                # taken off the round part, which the levels below spread per pixel. Where
                # that round part is wide (σ >= 4 px), the line blur is done on blocks of
                # f × f pixels (f <= σ/2), whose area means and bilinear upsampling add
                # (f/2)² px² that are taken off the round part too.
                mean_off = float((off[r0:r1, c0:c1] * mine).sum()) / n_own
                lam4 = 2.0 * float(b4) * abs(mean_off) * astig
                phi = 0.5 * math.atan2(v.astigmatism[1], v.astigmatism[0])
                if mean_off < 0.0:
                    phi += 0.5 * math.pi
                round4 = float(np.where(mine, s4[r0:r1, c0:c1], np.inf).min()) - lam4
                fl = 1 if round4 < 64.0 else min(2 ** int(math.log2(math.sqrt(round4) / 4)), 16)
                line, splat = _line_kernel(lam4 / 2.0 / fl ** 2, math.cos(phi), math.sin(phi))
                spread4 = lam4 + 4.0 * splat * fl ** 2 + (fl * fl if fl > 1 else 0.0)
            pad = int(math.ceil(3 * _level_sigma(top))) + 2 + \
                (0 if line is None else fl * (line.shape[0] // 2 + 1))
            rs = slice(max(r0 - pad, 0), min(r1 + pad, h))
            cs = slice(max(c0 - pad, 0), min(c1 + pad, w))
            if out is None:
                # The farthest band lies behind everything: beyond its spot's reach from
                # its own pixels it is its mean colour (what its hole-fill tends to).
                mean_far = _masked_mean(yld[r0:r1, c0:c1], mine)
                out = np.full((h, w), mean_far, np.float32)
                first = True
            else:
                first = False
            bb = band[rs, cs]
            y = yld[rs, cs]
            if line is None:
                s4b = s4[rs, cs]
                klo, fr = lo[rs, cs], frac[rs, cs]
            else:
                # the round part, less the line and what its kernel adds
                s4b = np.maximum(s4[rs, cs] - np.float32(spread4), a4)
                klo, fr = _levels(s4b)
            own = bb == b
            cover = bb <= b
            n_cover = int(np.count_nonzero(cover))
            if n_cover > n_own:
                # Hidden parts take the band's mean spot and a colour filled in from around
                # them (regularised normalised convolution at 2 px: it tends to the band's
                # mean colour far from any of its pixels), done on 2 × 2 blocks (σ 0.87
                # blocks, the round trip's ~1 px² making up the 4 px²; half the full
                # resolution's time in a frame of the moving cantilever): it is only ever
                # seen through a spot, under an occluder's edge.
                ownf = own.astype(np.float32)
                hid = cover & ~own
                mlo, mfr = _levels(np.array([_masked_mean(s4b, own)], np.float32))
                klo = klo * own + mlo[0] * hid
                fr = fr * ownf + mfr[0] * hid
                colour = y * ownf
                mean = np.float32(_masked_mean(y, own))
                eps = np.float32(1e-3)
                cb, ob = (self._gaussian(_block_mean(im, 2), FILL_SIGMA_BLOCKS)
                          for im in (colour, ownf))
                cb += eps * mean
                cb /= ob + eps
                fill = _upsample(cb, 2, y.shape)
                fill += ownf * (y - fill)
            else:
                fill = y
            if n_cover < own.size:
                klo = klo * cover + NO_LEVEL * ~cover       # farther bands: no share here
            w_lo = one - fr
            # levels in use: from the lowest in the coverage (NO_LEVEL + 64 is above all)
            k0 = int((klo + np.int8(64) * ~cover).min())
            k1 = int(klo.max()) + 1
            blurred = alpha = None
            below = None
            tmp = np.empty_like(w_lo)
            for k in range(k0, k1 + 1):
                eq = klo == k
                if not (eq.any() or (below is not None and below.any())):
                    below = eq
                    continue
                wk = np.multiply(eq, w_lo)
                if below is not None:
                    wk += np.multiply(below, fr, out=tmp)
                below = eq
                col = fill * wk
                s = _level_sigma(k)
                if s == 0.0:
                    bc, ba = col, wk
                elif s <= GAUSSIAN_FULL:
                    bc, ba = self._gaussian(col, s), self._gaussian(wk, s)
                else:
                    # Blocks of f × f pixels (f <= σ/2): area means, blur at block scale,
                    # bilinear upsampling (which adds about (f/2)² px² of variance).
                    f = min(2 ** math.ceil(math.log2(s / 2.0)), 16)
                    sc = math.sqrt(max(s * s - (f / 2.0) ** 2, 0.25 * f * f)) / f
                    bc, ba = (_on_blocks(im, f, lambda b, sc=sc: self._gaussian(b, sc))
                              for im in (col, wk))
                if blurred is None:
                    blurred, alpha = bc, ba
                else:
                    blurred += bc
                    alpha += ba
            assert blurred is not None and alpha is not None
            if line is not None:
                blurred, alpha = (_on_blocks(im, fl, lambda b, k=line: cv2.filter2D(
                    b, -1, k, borderType=cv2.BORDER_REFLECT)) for im in (blurred, alpha))
            if first:
                out[rs, cs] = blurred / np.maximum(alpha, np.float32(1e-6))
            else:
                np.minimum(alpha, one, out=alpha)
                out[rs, cs] = blurred + (one - alpha) * out[rs, cs]
        assert out is not None                      # there is always a farthest band
        return out

    @staticmethod
    def _thin_objects(band: np.ndarray, dz: np.ndarray, owner: np.ndarray,
                      depth: float) -> np.ndarray:
        """``band`` with every object that is less than a band deep (its pixels' depths, by
        ``owner``) but lies across a band boundary moved wholly into its nearest band.

        Split, the farther part's layer is hole-filled under the nearer part (as behind an
        occluder) and spread with it, so out of focus the object's light is counted twice: a
        cantilever 110 µm above the micro-part, 2.5° about its length, 0.8 mm out of focus,
        raised the frame's mean signal by 19 % and its normalized variance from 5.8 (near
        focus) to 9.0, and the depth experiment's global autofocus climbed away from focus.
        Objects deeper than a band (an inclined plane) keep the per-pixel bands."""
        if int(band.min()) == int(band.max()):
            return band
        nb = int(band.max()) + 1                      # bands are numbered from 0
        # a histogram of (object, band): which bands each object's pixels fall in
        hist = np.bincount((owner.astype(np.int32) * nb + band).ravel(),
                           minlength=256 * nb).reshape(256, nb)
        step = 2.0 ** round(math.log2(depth))         # a band's depth (as _bands has it)
        out = band
        for k in (np.flatnonzero(hist[1:].any(axis=1)) + 1).tolist():   # 0: no object
            present = np.flatnonzero(hist[k])
            if present.size < 2:
                continue
            if present[-1] - present[0] >= 2:
                continue                              # a whole band between: deeper
            mask = owner == k
            z = dz[mask]
            if float(z.max()) - float(z.min()) < step:
                if out is band:
                    out = band.copy()
                out[mask] = int(present[0])
        return out

    @staticmethod
    def _bands(dz: np.ndarray, z_ref: float, depth: float) -> np.ndarray:
        """Depth band of every pixel (int32, 0 nearest): bands ``depth`` deep rounded to a
        power of two metres, on a grid of absolute depth (so fixed for the geometry)."""
        step = 2.0 ** round(math.log2(depth))
        base = math.floor((z_ref + float(dz.min())) / step)
        rel = np.float32(z_ref - base * step)          # < a few steps: float32 is exact enough
        return np.floor((dz + rel) * np.float32(1.0 / step)).astype(np.int32)

    @staticmethod
    def _gaussian(img: np.ndarray, sigma: float) -> np.ndarray:
        """Gaussian blur of σ pixels of ``img`` (the caller blurs large σ on blocks)."""
        if sigma <= 0.0:
            return img
        return cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)

    # -- 4 and 5: shot noise and detector ----------------------------------------------

    def _detect(self, signal: np.ndarray, v: View) -> np.ndarray:
        scale = np.float32(v.primaries * v.collection)
        mean = signal * scale
        full = 255.0 if v.bits == 8 else 65535.0
        if v.gaussian_noise is not None:
            # A camera: grey = full scale × (brightness + contrast × signal) + normal noise.
            grey = np.float32(full * v.brightness) + np.float32(full * v.contrast) * signal
            if v.noise:
                z = _NORMAL_LUT[np.frombuffer(self.rng.bytes(2 * grey.size), np.uint16)]
                grey += np.float32(v.gaussian_noise) * z.reshape(grey.shape)
            grey = np.clip(np.rint(grey), 0, full)
            return grey.astype(np.uint8 if v.bits == 8 else np.uint16)
        if v.noise:
            z = _NORMAL_LUT[np.frombuffer(self.rng.bytes(2 * mean.size), np.uint16)]
            counts = np.rint(mean + np.sqrt(mean) * z.reshape(mean.shape))
            low = mean < EXACT_POISSON_BELOW
            if low.any():
                counts[low] = self.rng.poisson(mean[low])
            np.maximum(counts, 0.0, out=counts)
        else:
            counts = mean
        grey = np.float32(full * v.brightness) + np.float32(full * v.contrast / scale) * counts
        grey = np.clip(np.rint(grey), 0, full)
        return grey.astype(np.uint8 if v.bits == 8 else np.uint16)


def _block_mean(img: np.ndarray, f: int) -> np.ndarray:
    """Means over f × f blocks (edge blocks padded by replication)."""
    h, w = img.shape
    hb, wb = -(-h // f), -(-w // f)
    if hb * f != h or wb * f != w:
        img = cv2.copyMakeBorder(img, 0, hb * f - h, 0, wb * f - w, cv2.BORDER_REPLICATE)
    return cv2.resize(img, (wb, hb), interpolation=cv2.INTER_AREA)


def _on_blocks(img: np.ndarray, f: int, op) -> np.ndarray:
    """``op`` applied to the means of f × f blocks, upsampled back bilinearly (f = 1: to
    the image itself); the round trip adds about (f/2)² px² of variance."""
    if f == 1:
        return op(img)
    return _upsample(op(_block_mean(img, f)), f, img.shape)


def _upsample(img: np.ndarray, f: int, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear upsampling of block values back to pixels (block centres aligned)."""
    h, w = img.shape
    up = cv2.resize(img, (w * f, h * f), interpolation=cv2.INTER_LINEAR)
    return up[:shape[0], :shape[1]]


def _levels(s4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the blur level below (2σ)² = ``s4`` px² (levels (2σ_k)² = 0, 1, 2, 4 …)
    and the share of the level above: s4 = (1 − frac)·L_lo + frac·L_lo+1. From the float's
    own exponent and mantissa (no logarithms)."""
    bits = s4.view(np.int32)
    big = s4 >= np.float32(1.0)
    lo = ((bits >> 23) - 126).astype(np.int8)            # exponent + 1
    lo *= big
    mant = ((bits & 0x7FFFFF) | 0x3F800000).view(np.float32) - np.float32(1.0)
    frac = mant * big
    frac += s4 * ~big
    np.clip(frac, 0.0, 1.0, out=frac)
    return lo, frac


def _line_kernel(var: float, ex: float, ey: float) -> tuple[np.ndarray, float]:
    """A normalised line blur: a 1-D Gaussian of variance ``var`` [px²] along (ex, ey),
    sampled every 0.05 px over ±4σ and splatted bilinearly on the pixel grid; with the
    variance the splat adds [px², per axis on average], for the caller to take off."""
    sd = math.sqrt(max(var, 0.0))
    r = int(math.ceil(4.0 * sd)) + 1
    t = np.arange(-4.0 * sd, 4.0 * sd + 1e-9, 0.05) if sd > 0 else np.zeros(1)
    g = np.exp(-0.5 * t * t / var) if sd > 0 else np.ones(1)
    x, y = t * ex + r, t * ey + r
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    k = np.zeros((2 * r + 2, 2 * r + 2))
    for dx, dy, wgt in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                        (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(k, (y0 + dy, x0 + dx), g * wgt)
    k = k[:2 * r + 1, :2 * r + 1]
    k /= k.sum()
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    spread = float((k * (xx * xx + yy * yy)).sum())
    return k.astype(np.float32), max(spread - var, 0.0) / 2.0


def _level_sigma(k: int) -> float:
    """σ [px] of blur level k: 0, then σ_k² = 0.25·2^(k−1) px²."""
    return 0.0 if k <= 0 else 0.5 * 2 ** ((k - 1) / 2)


def _masked_mean(a: np.ndarray, mask: np.ndarray) -> float:
    """The mean of float32 ``a`` where the bool ``mask`` is set (OpenCV's masked mean: one
    pass, no product array; the mask has at least one pixel)."""
    return float(cv2.mean(a, mask.view(np.uint8))[0])


def _block_extremes(a: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """Minimum and maximum of a float32 map over f × f blocks (edges replicated)."""
    kernel = np.ones((f, f), np.uint8)
    lo = cv2.erode(a, kernel, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)[::f, ::f]
    hi = cv2.dilate(a, kernel, anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)[::f, ::f]
    return lo, hi


def _present(band: np.ndarray, bmin: np.ndarray, bmax: np.ndarray, f: int) -> list[int]:
    """The bands that have pixels, far to near: counted when there are few bands (the
    usual case), else every block's extremes and the values in between inside the blocks
    that span more than two bands."""
    top = int(bmax.max())
    if int(bmin.min()) >= 0 and top < 4096:
        return np.flatnonzero(np.bincount(band.ravel(), minlength=top + 1))[::-1].tolist()
    found = set(np.unique(bmin).tolist()) | set(np.unique(bmax).tolist())
    rows, cols = np.nonzero(bmax - bmin >= 2)
    if rows.size:
        h, w = band.shape
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            found.update(np.unique(band[r * f:min(r * f + f, h), c * f:min(c * f + f, w)]
                                   ).tolist())
    return sorted((int(b) for b in found), reverse=True)
