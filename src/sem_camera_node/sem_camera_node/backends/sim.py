"""The simulated SEM column (ROS-free): scene, lens, scan timing and imperfections.

Time comes from an injected clock (the node's ROS clock, so the simulation honours
``use_sim_time`` and runs at the /clock real-time factor). A frame takes
height × (width × dwell + line flyback); the scene is rendered with the robot's TCP pose at the
middle of the scan (predicted from its latest poses, since rendering runs during the scan) and
the frame is returned no earlier than the end of the scan.

Imperfections (each sized realistically by default, each can be switched off with 0):
- objective-lens hysteresis: the lens' real focal plane lags the commanded working distance
  by up to half the ``hysteresis`` play, depending on the direction of approach (a dead band,
  like backlash); ``degauss`` puts the lens back on the commanded value;
- slow image drift: an Ornstein–Uhlenbeck velocity of r.m.s. ``drift_rate`` (correlation 60 s);
- slow stage drift: the sample and the robot on the stage move together in the image plane
  with an Ornstein–Uhlenbeck velocity of r.m.s. ``stage_drift`` (correlation 60 s); in
  parallel projection that is a shift of the image (so drawn as one), shown in the truth
  apart from the beam's drift;
- scan-line jitter: every line shifted along x by a normal offset of r.m.s. ``scan_jitter``;
- astigmatism: the column's own (``astigmatism``, hidden: only the truth shows it) drifts with
  an Ornstein–Uhlenbeck velocity of r.m.s. ``astigmatism_drift``; the stigmators add to it
  (both in metres of focal difference, see ``render.View.astigmatism``).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from sem_camera_node.backends.base import (
    Acquisition,
    BackendError,
    Capabilities,
    ColumnState,
    SemBackend,
)
from sem_camera_node.render import Renderer, View
from sem_camera_node.scene import Scene, load_scene
from sem_core.optics import FocusStepScale, pixel_size, primaries_per_pixel
from sem_core.transforms import Pose

__all__ = ['SimBackend', 'SimClock', 'SimSettings', 'VirtualClock']

DRIFT_CORRELATION = 60.0   # s


class SlowDrift:
    """A slowly drifting vector: it moves with an Ornstein–Uhlenbeck velocity of r.m.s.
    ``rate`` [units/s] and correlation time DRIFT_CORRELATION."""

    def __init__(self, start: np.ndarray, rng: np.random.Generator):
        self.value = start.astype(float)
        self._v = np.zeros_like(self.value)
        self._rng = rng

    def advance(self, dt: float, rate: float) -> None:
        if rate <= 0.0 or dt <= 0.0:
            return
        a = math.exp(-dt / DRIFT_CORRELATION)
        self.value = self.value + self._v * dt
        self._v = a * self._v + math.sqrt(1 - a * a) * self._rng.normal(
            0.0, rate, self.value.shape)


class SimClock:
    """What the simulator needs of a clock: seconds now, and a sleep until a time."""

    def now(self) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def sleep_until(self, t: float) -> bool:  # pragma: no cover - interface
        raise NotImplementedError


class VirtualClock(SimClock):
    """Simulated time that jumps instead of sleeping: offline runs (tests, benchmarks) take
    as long as the rendering, not as the scans."""

    def __init__(self, t0: float = 1000.0):
        self.t = t0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> bool:
        self.t = max(self.t, t)
        return True


@dataclass
class SimSettings:
    scene_file: Path
    scene_args: dict[str, str] = field(default_factory=dict)
    magnification: float = 8300.0
    working_distance: float = 9.6e-3
    beam_current: float = 100e-12
    aperture: float = 100e-6
    probe_diameter: float = 8e-9
    screen_width: float = 0.29
    collection: float = 0.5
    brightness: float = 0.1
    contrast: float = 0.2
    bits: int = 8
    line_flyback: float = 20e-6
    hysteresis: float = 5e-6
    drift_rate: float = 1e-9
    stage_drift: float = 2e-9
    scan_jitter: float = 5e-9
    edge_width: float = 0.5e-6
    noise: bool = True
    blur: bool = True
    seed: int = 0
    robot_base: Pose = field(default_factory=Pose.identity)   # SEM <- robot base
    focus_scale: FocusStepScale = field(default_factory=FocusStepScale)
    camera_pose: Pose = field(default_factory=Pose.identity)  # world (SEM frame) <- camera
    # instrument 'optical': a microscope camera (weak perspective, the IBVS and stereo papers)
    instrument: str = 'sem'
    pixel_pitch: float = 9.9e-6          # sensor pixel [m]; pixel size = pitch / M
    numerical_aperture: float = 0.035    # light-cone half angle asin(NA)
    wavelength: float = 550e-9
    kappa1: float = 0.0                  # radial distortion on the sensor [1/m²]
    gaussian_noise: float = 2.0          # grey levels r.m.s.
    frame_period: float = 1.0 / 33.0     # s
    # astigmatism of the column at start (0°/90°, 45°/135°) [m of focal difference], hidden
    astigmatism: tuple[float, float] = (0.0, 0.0)
    astigmatism_drift: float = 0.0       # r.m.s. speed of its drift [m/s]
    stigmator_limit: float = 50e-6       # each stigmator within ± this [m]


class SimBackend(SemBackend):
    def __init__(self, settings: SimSettings, clock: SimClock,
                 tcp_pose: Callable[[float], Pose | None] | None = None):
        self.s = settings
        self.clock = clock
        self.tcp_pose = tcp_pose or (lambda t: None)
        self.scene: Scene = load_scene(settings.scene_file, settings.scene_args)
        self.renderer = Renderer(self.scene, settings.seed)
        self.rng = np.random.default_rng(settings.seed + 1)
        self._lock = threading.Lock()
        self._commanded = float(settings.working_distance)
        self._lens = float(settings.working_distance)
        self._magnification = float(settings.magnification)
        self._drift = SlowDrift(np.zeros(2), self.rng)
        self._astigmatism = SlowDrift(np.array(settings.astigmatism, dtype=float),
                                      np.random.default_rng(settings.seed + 2))
        self._stigmator = np.zeros(2)
        self._stage = SlowDrift(np.zeros(2), np.random.default_rng(settings.seed + 3))
        self._t_last: float | None = None
        self._t_end: float | None = None
        self._aborted = False
        self._distortion_maps: tuple | None = None       # ((w, h), map_x, map_y)

    # -- column ------------------------------------------------------------------------

    def capabilities(self) -> Capabilities:
        return Capabilities('sim', simulated=True, degauss=True, stigmator=not self.optical,
                            truth=True, bits=(8, 16))

    def working_distance(self) -> float:
        return self._commanded

    def lens_working_distance(self) -> float:
        """Where the lens really focuses (hysteresis included); simulation truth."""
        return self._lens

    def set_working_distance(self, wd: float) -> None:
        if not (math.isfinite(wd) and wd > 0):
            raise BackendError(f'working distance {wd!r} is not a positive finite number')
        with self._lock:
            half = self.s.hysteresis / 2
            if wd > self._lens + half:
                self._lens = wd - half
            elif wd < self._lens - half:
                self._lens = wd + half
            self._commanded = wd

    def degauss(self) -> None:
        with self._lock:
            self._lens = self._commanded

    def magnification(self) -> float:
        return self._magnification

    def set_magnification(self, magnification: float) -> None:
        if not (math.isfinite(magnification) and magnification > 0):
            raise BackendError(f'magnification {magnification!r} is not positive and finite')
        self._magnification = float(magnification)

    def stigmator(self) -> tuple[float, float]:
        return float(self._stigmator[0]), float(self._stigmator[1])

    def set_stigmator(self, x: float, y: float) -> None:
        lim = self.s.stigmator_limit
        for name, val in (('stigmator_x', x), ('stigmator_y', y)):
            if not (math.isfinite(val) and abs(val) <= lim):
                raise BackendError(f'{name} {val!r} m is not within ±{lim} m')
        with self._lock:
            self._stigmator = np.array([x, y], dtype=float)

    def abort(self) -> None:
        self._aborted = True

    # -- scanning ----------------------------------------------------------------------

    def frame_period(self, width: int, height: int, dwell_time: float) -> float:
        if self.s.instrument == 'optical':
            return self.s.frame_period
        return height * (width * dwell_time + self.s.line_flyback)

    @property
    def optical(self) -> bool:
        return self.s.instrument == 'optical'

    def pixel_size(self, width: int) -> float:
        if self.optical:
            return self.s.pixel_pitch / self._magnification
        return pixel_size(self._magnification, width, self.s.screen_width)

    def acquire(self, width: int, height: int, dwell_time: float) -> Acquisition:
        self._aborted = False
        # The next scan starts when the last one ended, unless we are more than two frames
        # late (rendering slower than scanning): then it starts now, and frames come slower.
        # (Being late by less absorbs a coarse /clock.)
        t0 = self.clock.now()
        period = self.frame_period(width, height, dwell_time)
        if self._t_end is not None and t0 - self._t_end < 2.0 * period:
            t0 = self._t_end
        mid = t0 + period / 2
        # Rendering runs while the frame is "scanned", with the robot's pose at mid-scan as
        # predicted from its latest poses (the pose provider extrapolates).
        with self._lock:
            lens, commanded, mag = self._lens, self._commanded, self._magnification
            stig = self._stigmator.copy()
        dt = 0.0 if self._t_last is None else max(0.0, mid - self._t_last)
        self._t_last = mid
        if not self.optical:                     # a camera does not drift like a beam
            self._drift.advance(dt, self.s.drift_rate)
            self._astigmatism.advance(dt, self.s.astigmatism_drift)
            self._stage.advance(dt, self.s.stage_drift)
        astig = (0.0, 0.0) if self.optical else tuple(self._astigmatism.value + stig)
        px = self.pixel_size(width)
        to_cam = self.s.camera_pose.inverse()
        frames = {'sem': to_cam, 'tcp': to_cam @ self._tcp_in_sem(mid)}
        jitter = (self.rng.normal(0.0, self.s.scan_jitter, height)
                  if self.s.scan_jitter > 0 and not self.optical else None)
        n = primaries_per_pixel(self.s.beam_current, dwell_time)
        view = View(width, height, px, lens, lens, self.s.aperture, self.s.probe_diameter, n,
                    self.s.collection, self.s.brightness, self.s.contrast, self.s.bits,
                    (float(self._drift.value[0] + self._stage.value[0]),
                     float(self._drift.value[1] + self._stage.value[1])), jitter, frames,
                    self.s.edge_width, self.s.noise, self.s.blur, astigmatism=astig)
        if self.optical:
            na = self.s.numerical_aperture
            view.semi_angle = math.asin(na)
            view.probe_diameter = 0.84 * self.s.wavelength / na    # 4σ of the diffraction spot
            view.gaussian_noise = self.s.gaussian_noise
            view.shift = (0.0, 0.0)
        frame = self.renderer.render(view)
        truth = self._truth(view, frames)
        image = frame.image
        if self.optical and self.s.kappa1 != 0.0:
            image = self._distort(image)
            truth['object_u'], truth['object_v'] = self._distort_point(
                truth['object_u'], truth['object_v'], width, height)
        self._t_end = t0 + period
        self.clock.sleep_until(self._t_end)
        if self._aborted:
            raise BackendError('scan aborted')
        state = ColumnState(commanded, mag, px, dwell_time, self.s.focus_scale.step(commanded),
                            self.s.beam_current, self.s.aperture, float(stig[0]),
                            float(stig[1]))
        return Acquisition(image, state, mid, period, truth, frame.timings)

    # -- optical distortion ----------------------------------------------------------------

    def _distort_point(self, u: float, v: float, w: int, h: int) -> tuple[float, float]:
        """Undistorted → distorted pixel: x_d = x_u (1 + κ₁ r_u²), r on the sensor [m]."""
        cx, cy, p = (w - 1) / 2, (h - 1) / 2, self.s.pixel_pitch
        dx, dy = (u - cx) * p, (v - cy) * p
        f = 1.0 + self.s.kappa1 * (dx * dx + dy * dy)
        return cx + dx * f / p, cy + dy * f / p

    def _distort(self, img: np.ndarray) -> np.ndarray:
        h, w = img.shape
        if self._distortion_maps is None or self._distortion_maps[0] != (w, h):
            cx, cy, p = (w - 1) / 2, (h - 1) / 2, self.s.pixel_pitch
            v, u = np.mgrid[0:h, 0:w].astype(np.float32)
            dx, dy = (u - cx) * p, (v - cy) * p
            # inverse of the model to first order: x_u = x_d / (1 + κ₁ r_d²)
            f = 1.0 / (1.0 + self.s.kappa1 * (dx * dx + dy * dy))
            self._distortion_maps = ((w, h), (cx + dx * f / p).astype(np.float32),
                                     (cy + dy * f / p).astype(np.float32))
        _, map_x, map_y = self._distortion_maps          # built once per frame size
        return cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _tcp_in_sem(self, t: float) -> Pose:
        """The TCP in the world (SEM) frame."""
        tcp = self.tcp_pose(t)
        return self.scene.default_tcp_pose if tcp is None else self.s.robot_base @ tcp

    def reference_point(self, frames: dict[str, Pose]) -> np.ndarray:
        """The truth point in the SEM frame: the TCP, or a named object's origin."""
        if self.scene.reference == 'tcp':
            return frames['tcp'].p
        obj = next(o for o in self.scene.objects if o.name == self.scene.reference)
        return (frames[obj.attach] @ obj.pose).p

    def _truth(self, view: View, frames: dict[str, Pose]) -> dict[str, float]:
        p = self.reference_point(frames)
        cx, cy = (view.width - 1) / 2, (view.height - 1) / 2
        best = self.renderer.surface_depth(float(p[0]), float(p[1]), frames)
        return {
            'best_focus_wd': best,
            'object_depth': float(p[2]),
            'object_u': float((p[0] + view.shift[0]) / view.pixel_size + cx),
            'object_v': float((p[1] + view.shift[1]) / view.pixel_size + cy),
            'lens_wd': float(view.focus_z),
            'drift_x': float(self._drift.value[0]),      # the beam's (optical: 0)
            'drift_y': float(self._drift.value[1]),
            'stage_x': float(self._stage.value[0]),      # the stage's (optical: 0)
            'stage_y': float(self._stage.value[1]),
            'astigmatism_x': float(view.astigmatism[0]),
            'astigmatism_y': float(view.astigmatism[1]),
        }
