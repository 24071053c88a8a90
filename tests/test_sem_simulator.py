"""The simulated SEM column without ROS: noise, focus, depth of field, hysteresis, geometry.

The simulator runs on a virtual clock here (sleep_until jumps), so these tests take seconds;
the same backend runs in the node on ROS time (tests/test_sem_camera_node.py).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sem_camera_node.backends.base import BackendError
from sem_camera_node.backends.sim import SimBackend, SimSettings, VirtualClock
from sem_camera_node.scene import SceneError, load_scene
from sem_core.optics import FocusStepScale, depth_of_field
from sem_core.transforms import Pose, matrix_from_quat, rpy_matrix
from sem_experiments.calibration import sphere_roi
from sem_experiments.focus_sim import focus_curve

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / 'config' / 'scenes'
TEST_SCENES = ROOT / 'tests' / 'data' / 'scenes'



def backend(scene: Path, tcp_pose=None, **kw) -> SimBackend:
    kw.setdefault('drift_rate', 0.0)
    kw.setdefault('stage_drift', 0.0)
    kw.setdefault('scan_jitter', 0.0)
    return SimBackend(SimSettings(scene_file=scene, **kw), VirtualClock(), tcp_pose=tcp_pose)


def normalized_variance(img: np.ndarray) -> float:
    """Eq. 1 of the autofocus paper, written here independently of the autofocus node."""
    x = img.astype(np.float64)
    mu = x.mean()
    return float(((x - mu) ** 2).mean() / mu)


def test_snr_doubles_from_180_to_720_ns():
    sem = backend(TEST_SCENES / 'flat.yaml', hysteresis=0.0)
    black = 255 * sem.s.brightness
    snr = {}
    for dwell in (180e-9, 720e-9):
        values = []
        for _ in range(4):
            img = sem.acquire(256, 256, dwell).image[32:224, 32:224].astype(float)
            values.append((img.mean() - black) / img.std())
        snr[dwell] = float(np.mean(values))
    ratio = snr[720e-9] / snr[180e-9]
    print(f'SNR {snr[180e-9]:.2f} at 180 ns, {snr[720e-9]:.2f} at 720 ns: ratio {ratio:.3f}')
    assert 2.0 * 0.85 <= ratio <= 2.0 * 1.15


def test_grey_level_does_not_depend_on_dwell():
    sem = backend(TEST_SCENES / 'flat.yaml', hysteresis=0.0)
    means = [sem.acquire(128, 128, d).image.mean() for d in (180e-9, 720e-9)]
    assert abs(means[0] - means[1]) < 1.0


def spectrum(img: np.ndarray) -> np.ndarray:
    x = img.astype(np.float64)
    x -= x.mean()
    win = np.hanning(x.shape[0])[:, None] * np.hanning(x.shape[1])[None, :]
    return np.abs(np.fft.fft2(x * win)) ** 2


def spot_sigma(defocused: np.ndarray, focused_power: np.ndarray) -> float:
    """Beam σ [px] from the image: P_defocused / P_focused = exp(-4π²σ²k²) (low k)."""
    h, w = defocused.shape
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.fftfreq(w)[None, :]
    k2 = kx ** 2 + ky ** 2
    band = (k2 > 0.03 ** 2) & (k2 < 0.22 ** 2)
    ratio = spectrum(defocused)[band] / focused_power[band]
    ok = ratio > 1e-6
    slope = np.polyfit(k2[band][ok], np.log(ratio[ok]), 1)[0]
    return math.sqrt(max(-slope, 0.0) / (4 * math.pi ** 2))


@pytest.mark.parametrize('magnification', [3800.0, 5300.0, 8300.0])
def test_depth_of_field_matches_the_formula(magnification):
    """The in-focus range where the beam spot measured in the image is <= 2 px across."""
    width = 256
    sem = backend(TEST_SCENES / 'texture.yaml', magnification=magnification, noise=False,
                  hysteresis=0.0, bits=16)
    wd_surface = 9.6e-3
    dof = depth_of_field(sem.s.aperture, wd_surface, magnification, width, sem.s.screen_width)
    sem.set_working_distance(wd_surface)
    focused = spectrum(sem.acquire(width, width, 1e-6).image)
    offsets = np.linspace(-0.9, 0.9, 37) * dof
    sigmas = []
    for dz in offsets:
        sem.set_working_distance(wd_surface + dz)
        sigmas.append(spot_sigma(sem.acquire(width, width, 1e-6).image, focused))
    sigmas = np.array(sigmas)
    inside = sigmas <= 0.5          # spot diameter 4σ <= 2 px
    assert inside[len(offsets) // 2] and not inside[0] and not inside[-1]
    idx = np.flatnonzero(inside)
    i0, i1 = idx[0], idx[-1]
    lo = np.interp(0.5, [sigmas[i0], sigmas[i0 - 1]], [offsets[i0], offsets[i0 - 1]])
    hi = np.interp(0.5, [sigmas[i1], sigmas[i1 + 1]], [offsets[i1], offsets[i1 + 1]])
    measured = hi - lo
    print(f'×{magnification:.0f}: measured DOF {measured * 1e6:.1f} µm, '
          f'2ρW/(AM) = {dof * 1e6:.1f} µm, ratio {measured / dof:.3f}')
    assert abs(measured / dof - 1.0) <= 0.20
    assert abs((hi + lo) / 2) < dof / 10          # centred on the surface


def sphere_sweep(sem: SimBackend, wds, size=512):
    """Normalized variance in a window on the sphere (its central 60 %)."""
    values = []
    for wd in wds:
        sem.set_working_distance(wd)
        acq = sem.acquire(size, size, 360e-9)
        u, v = acq.truth['object_u'], acq.truth['object_v']
        half = int(0.6 * 5e-6 / acq.state.pixel_size / math.sqrt(2))
        roi = acq.image[int(v) - half:int(v) + half, int(u) - half:int(u) + half]
        values.append(normalized_variance(roi))
    return np.array(values)


def peak_of(x: np.ndarray, y: np.ndarray) -> float:
    """Peak of a sampled curve: a parabola through the top five samples."""
    k = int(np.argmax(y))
    sl = slice(max(k - 2, 0), min(k + 3, len(y)))
    a, b, _ = np.polyfit(x[sl], y[sl], 2)
    return -b / (2 * a)


def test_sharpness_peaks_at_best_focus():
    sem = backend(SCENES / 'sphere.yaml', magnification=8300.0, hysteresis=0.0)
    first = sem.acquire(256, 256, 360e-9)
    best = first.truth['best_focus_wd']
    dof = depth_of_field(sem.s.aperture, best, 8300.0, 512, sem.s.screen_width)
    wds = best + np.linspace(-2.0, 2.0, 41) * dof
    s = sphere_sweep(sem, wds)
    peak = peak_of(wds, s)
    print(f'sharpness peak {(peak - best) * 1e6:+.2f} µm from best focus (DOF {dof * 1e6:.1f} µm)')
    assert abs(peak - best) <= dof / 4
    assert s[0] < 0.8 * s.max() and s[-1] < 0.8 * s.max()   # a real peak, not a plateau


@pytest.mark.parametrize('scene, magnification, size, dwell, roi', [
    ('sphere', 4000.0, 256, 7.5e-6, sphere_roi(256, 256)),   # the calibration's ROI
    ('particles', 25000.0, 512, 180e-9, None),
])
def test_the_sharpness_curve_has_no_steps(scene, magnification, size, dwell, roi):
    """Noise-free, over ±3 DOF: every step of the normalized variance between neighbouring
    working distances is what the curve's own slope gives, within 2 % (the layered blur of
    the first release had −23 % steps where a thin bright limb crossed a blur level)."""
    c = focus_curve(scene, magnification, size, dwell, roi, span_dof=3.0, samples=121)
    i, excess, step, slope = c.largest_step()
    print(f'{scene}: largest departure {excess * 100:.2f} % at {c.offsets[i] / c.dof:+.2f} DOF '
          f'(step {step * 100:+.2f} %, slope gives {slope * 100:+.2f} %); peak at '
          f'{c.offsets[np.argmax(c.values)] / c.dof:+.3f} DOF')
    assert excess <= 0.02
    assert abs(c.offsets[np.argmax(c.values)]) <= 0.1 * c.dof


def axis_sigma(defocused: np.ndarray, focused_power: np.ndarray, axis: int) -> float:
    """Spot σ [px] along image x (axis 1) or y (axis 0): the power-spectrum ratio along
    that frequency axis only (the other frequency near 0)."""
    h, w = defocused.shape
    ky = np.fft.fftfreq(h)[:, None] + 0 * np.fft.fftfreq(w)[None, :]
    kx = np.fft.fftfreq(w)[None, :] + 0 * ky
    along, other = (kx, ky) if axis == 1 else (ky, kx)
    band = (np.abs(along) > 0.03) & (np.abs(along) < 0.22) & (np.abs(other) < 0.02)
    ratio = spectrum(defocused)[band] / focused_power[band]
    ok = ratio > 1e-6
    slope = np.polyfit(along[band][ok] ** 2, np.log(ratio[ok]), 1)[0]
    return math.sqrt(max(-slope, 0.0) / (4 * math.pi ** 2))


def astigmatic_column(a0: float, a1: float) -> SimBackend:
    return backend(TEST_SCENES / 'texture.yaml', magnification=8300.0, noise=False,
                   hysteresis=0.0, bits=16, astigmatism=(a0, a1))


def test_defocus_keeps_the_signal_of_a_thin_object_across_depth_bands():
    """Out of focus, the frame's signal stays and its sharpness falls, wherever a thin tilted
    object lies against the renderer's depth bands. The depth experiment's third run: the true
    robot holds the cantilever 110 µm above the micro-part, turned 2.5° about its length (its
    face spans 0.9 µm of depth), and a band boundary crossed that face: the farther part was
    hole-filled under the nearer and counted twice, so 0.8 mm out of focus the frame's mean
    rose by 19 % and its normalized variance from 5.4 to 8.1 (its global autofocus then
    climbed away from focus). The same pose also 0.5 and 1 µm off, and the robot base of
    config/sem_camera_node.yaml; the TCP as robot_driver_node published it."""
    import yaml
    cfg = yaml.safe_load((ROOT / 'config' / 'sem_camera_node.yaml').read_text())
    b = cfg['/**']['ros__parameters']['robot_base_pose']
    R = matrix_from_quat([0.0032153467, 0.0016129281, -0.9997540257, 0.0218848828])
    p = np.array([0.6759450e-3, 6.3199595e-3, 8.3809680e-3])
    rises = []
    for d in (0.0, 0.5e-6, 1.0e-6):
        tcp = Pose(R, p + np.array([d, -d, d]))
        sem = backend(SCENES / 'cantilever.yaml', lambda t, tcp=tcp: tcp, magnification=8300.0,
                      noise=False, hysteresis=0.0, robot_base=Pose.from_xyz_rpy(b[:3], b[3:]))
        frames = []
        for wd in (9.5937e-3, 10.3733e-3):
            sem.set_working_distance(wd)
            frames.append(sem.acquire(512, 512, 180e-9).image)
        near, far = frames
        rises.append(far.astype(float).mean() / near.astype(float).mean() - 1.0)
        assert normalized_variance(far) < normalized_variance(near), d
    print('mean signal 0.8 mm out of focus against near focus: '
          + ', '.join(f'{r:+.2%}' for r in rises))
    assert max(abs(r) for r in rises) < 0.02


def test_astigmatism_blurs_the_two_axes_apart_and_stigmators_cancel_it():
    """An astigmatic column (a0 = 0.75 DOF): at its two line foci, a WD a0 above and below
    the round focus, the spot is sharp along one image axis and σ = θa0/px along the other;
    halfway, round with σ = θa0/2px. Stigmators set to −a0 restore the round in-focus spot
    and the very frame of a column without astigmatism."""
    size, surface = 256, 9.6e-3
    plain = astigmatic_column(0.0, 0.0)
    focused = spectrum(plain.acquire(size, size, 1e-6).image)
    px = plain.pixel_size(size)
    dof = depth_of_field(plain.s.aperture, surface, 8300.0, size, plain.s.screen_width)
    a0 = 0.75 * dof
    theta = plain.s.aperture / (2 * surface)
    sem = astigmatic_column(a0, 0.0)
    measured = {}
    for name, wd in (('below', surface - a0), ('round', surface), ('above', surface + a0)):
        sem.set_working_distance(wd)
        acq = sem.acquire(size, size, 1e-6)
        measured[name] = (axis_sigma(acq.image, focused, 1), axis_sigma(acq.image, focused, 0))
        assert acq.truth['astigmatism_x'] == a0 and acq.truth['astigmatism_y'] == 0.0
    line = theta * a0 / px                    # σ along the blurred axis at a line focus
    print(f'a0 {a0 * 1e6:.1f} µm: σ (x, y) [px] ' + ', '.join(
        f'{k} ({x:.2f}, {y:.2f})' for k, (x, y) in measured.items()) +
        f'; model {line:.2f} at the line foci, {line / 2:.2f} round')
    # focal plane a0 nearer the lens than the surface: Δz = +a0, the x extent 2a0 θ/2
    bx, by = measured['below']
    assert abs(bx / line - 1) < 0.15 and by < 0.3 * line
    ax, ay = measured['above']
    assert abs(ay / line - 1) < 0.15 and ax < 0.3 * line
    rx, ry = measured['round']
    assert abs(rx / (line / 2) - 1) < 0.2 and abs(ry / (line / 2) - 1) < 0.2

    sem.set_working_distance(surface)
    sem.set_stigmator(-a0, 0.0)
    stigmated = sem.acquire(size, size, 1e-6)
    assert stigmated.truth['astigmatism_x'] == 0.0
    assert (stigmated.state.stigmator_x, stigmated.state.stigmator_y) == (-a0, 0.0)
    assert np.array_equal(stigmated.image, plain.acquire(size, size, 1e-6).image)


def test_diagonal_astigmatism_blurs_along_a_diagonal():
    size, surface = 256, 9.6e-3
    sem = astigmatic_column(0.0, 40e-6)
    sem.set_working_distance(surface - 40e-6)           # Δz = +a1: the line along 45°
    img = sem.acquire(size, size, 1e-6).image.astype(np.float64)
    along = float(np.mean((img[1:, 1:] - img[:-1, :-1]) ** 2))      # along (1, 1)
    across = float(np.mean((img[1:, :-1] - img[:-1, 1:]) ** 2))     # along (1, −1)
    print(f'diagonal differences: along the line {along:.1f}, across it {across:.1f}')
    assert along < 0.5 * across


def test_stigmator_commands_out_of_range_or_not_finite_are_refused():
    sem = astigmatic_column(10e-6, -5e-6)
    for x, y in ((math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0), (51e-6, 0.0),
                 (0.0, -1.0)):
        with pytest.raises(BackendError, match=r'stigmator_[xy]'):
            sem.set_stigmator(x, y)
    assert sem.stigmator() == (0.0, 0.0)
    sem.set_stigmator(-10e-6, 5e-6)
    assert sem.acquire(64, 64, 1e-6).truth['astigmatism_x'] == 0.0


def test_the_column_astigmatism_drifts_slowly():
    sem = backend(TEST_SCENES / 'texture.yaml', astigmatism=(2e-6, 0.0),
                  astigmatism_drift=1e-8)
    first = sem.acquire(64, 64, 1e-6).truth
    path = []
    for _ in range(600):                                  # 600 frames of 0.5 s: 300 s
        sem.clock.sleep_until(sem.clock.now() + 0.5)
        t = sem.acquire(64, 64, 1e-6).truth
        path.append((t['astigmatism_x'] - first['astigmatism_x'],
                     t['astigmatism_y'] - first['astigmatism_y']))
    moved = np.hypot(*np.array(path).T)
    print(f'astigmatism moved {moved[-1] * 1e6:.2f} µm in 300 s at 10 nm/s r.m.s.; largest '
          f'step between frames {np.max(np.abs(np.diff(moved))) * 1e9:.2f} nm')
    assert 0.1e-6 < moved[-1] < 10e-6
    assert np.max(np.abs(np.diff(moved))) < 0.1e-6


def test_hysteresis_depends_on_approach_and_degauss_clears_it():
    play = 20e-6
    sem = backend(SCENES / 'sphere.yaml', magnification=8300.0, hysteresis=play)
    c = 9.6e-3
    sem.set_working_distance(c + 100e-6)
    sem.set_working_distance(c)
    from_above = sem.lens_working_distance()
    sem.set_working_distance(c - 100e-6)
    sem.set_working_distance(c)
    from_below = sem.lens_working_distance()
    assert from_above - from_below == pytest.approx(play, abs=1e-12)
    sem.degauss()
    after_below = sem.lens_working_distance()
    sem.set_working_distance(c + 100e-6)
    sem.set_working_distance(c)
    sem.degauss()
    assert sem.lens_working_distance() == pytest.approx(after_below) == pytest.approx(c)

    # The images agree: sweeping up and sweeping down, the sharpness peaks a play apart.
    best = sem.acquire(256, 256, 360e-9).truth['best_focus_wd']
    wds = best + np.linspace(-60e-6, 60e-6, 31)
    sem.set_working_distance(wds[0] - 100e-6)
    up = peak_of(wds, sphere_sweep(sem, wds))
    sem.set_working_distance(wds[-1] + 100e-6)
    down = peak_of(wds[::-1], sphere_sweep(sem, wds[::-1]))
    print(f'peak sweeping up {(up - best) * 1e6:+.1f} µm, down {(down - best) * 1e6:+.1f} µm')
    assert up - down == pytest.approx(play, abs=6e-6)


def test_rotated_held_target_is_where_truth_says():
    """The grid target turned about all three axes: its centre dot's centroid is the TCP."""
    sem = backend(SCENES / 'grid.yaml', magnification=4850.0, noise=False, hysteresis=0.0)
    rng = np.random.default_rng(3)
    home = sem.scene.default_tcp_pose
    for _ in range(4):
        turn = rpy_matrix(*rng.uniform(-0.35, 0.35, 3))
        offset = rng.uniform(-8e-6, 8e-6, 3)
        pose = Pose(turn @ home.R, home.p + offset)
        sem.tcp_pose = lambda t, pose=pose: pose        # robot base == SEM frame here
        acq = sem.acquire(512, 512, 200e-9)
        u, v = acq.truth['object_u'], acq.truth['object_v']
        img = acq.image.astype(float)
        # The centre dot: gold pixels (above midway between silicon and gold) connected to
        # the truth position.
        silicon = np.median(img)
        gold = img[int(round(v)) - 1:int(round(v)) + 2, int(round(u)) - 1:int(round(u)) + 2].mean()
        bright = (img > 0.5 * (silicon + gold)).astype(np.uint8)
        _, labels, _, cents = cv2.connectedComponentsWithStats(bright)
        k = labels[int(round(v)), int(round(u))]
        assert k > 0, 'no dot at the truth position'
        cu, cv_ = cents[k]
        print(f'dot centroid ({cu:.2f}, {cv_:.2f}), truth ({u:.2f}, {v:.2f})')
        assert math.hypot(cu - u, cv_ - v) <= 0.5


def test_depth_varies_per_pixel_not_per_frame():
    """On the inclined plane the blur follows depth: focused rows sharp, far rows blurred."""
    sem = backend(SCENES / 'inclined.yaml', magnification=5300.0, noise=False,
                  hysteresis=0.0, scene_args={'inclination': str(math.radians(60.0))})
    img = sem.acquire(512, 512, 200e-9).image.astype(float)
    lap = np.abs(np.diff(img, 2, axis=1))
    middle, top = lap[236:276].mean(), lap[:40].mean()
    assert middle > 3 * top


def test_focus_step_scale():
    scale = FocusStepScale()
    assert scale.wd(0) == 50e-3 and scale.wd(813) == 50e-3
    assert scale.wd(4000) == 1e-3 and scale.wd(1713) == pytest.approx(1e-3)
    wds = [scale.wd(f) for f in range(813, 1714)]
    assert all(a > b for a, b in itertools.pairwise(wds))
    assert scale.wd(scale.step(9.6e-3)) == pytest.approx(9.6e-3, abs=1e-9)
    assert 5e-6 < scale.wd_per_step(9.6e-3) < 20e-6
    with pytest.raises(ValueError):
        FocusStepScale(coefficients=(9.6e-3, -9e-3, 53.6e-3, 160e-3, 40e-3))


def test_scene_errors_are_clear(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('objects:\n  - {shape: cone, material: gold}\n')
    with pytest.raises(SceneError, match='unknown shape'):
        load_scene(bad)
    bad.write_text('objects:\n  - {shape: sphere, radius: 1e-6, material: unobtainium}\n')
    with pytest.raises(SceneError, match='unknown material'):
        load_scene(bad)
    with pytest.raises(SceneError, match='takes no argument'):
        load_scene(SCENES / 'sphere.yaml', {'inclination': '1'})


def test_a_tiled_pattern_repeats_across_its_plane():
    """The particle sample is a 40 µm tile over 600 µm: the field at ×4000 (72 µm) holds no
    edge of the sample, and the pattern one tile further on is the same."""
    scene = load_scene(SCENES / 'particles.yaml')
    pattern = next(o for o in scene.objects if o.name == 'substrate').pattern
    tile = pattern.height.shape[1] * pattern.resolution
    assert abs(tile - 40e-6) < 1e-9 and pattern.wrap
    step = 50e-9                                   # plane coordinates of a 64 × 64 grid
    here = pattern.warp([-10e-6, step, 0.0], [-10e-6, 0.0, step], (64, 64))
    there = pattern.warp([-10e-6 + tile, step, 0.0], [-10e-6 - tile, 0.0, step], (64, 64))
    assert here[0].max() > 100e-9                  # particles in the window
    assert np.allclose(here[0], there[0], atol=2e-9) and np.array_equal(here[1], there[1])
    sem = backend(SCENES / 'particles.yaml', magnification=4000.0)
    img = sem.acquire(512, 512, 180e-9).image.astype(float)
    print(f'×4000: quarter means {[round(float(q.mean()), 1) for q in np.array_split(img, 4)]}')
    assert max(q.mean() for q in np.array_split(img, 4)) < 1.5 * min(
        q.mean() for q in np.array_split(img, 4))        # no holder in the field


@pytest.mark.parametrize('scene', sorted(p.stem for p in SCENES.glob('*.yaml')))
def test_every_scene_renders_with_texture(scene):
    sem = backend(SCENES / f'{scene}.yaml', magnification=8300.0)
    img = sem.acquire(256, 256, 180e-9).image
    assert img.shape == (256, 256) and img.dtype == np.uint8
    assert 10 < img.mean() < 245 and img.std() > 3
