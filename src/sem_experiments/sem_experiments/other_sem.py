"""A second SEM that speaks the contract, written apart from sem_camera_node's renderer.

The autofocus node must work on any instrument that publishes ``sem/image`` + ``sem/state``
and obeys ``sem/working_distance_cmd`` / ``sem/focus_step_cmd``; a node tuned on one
simulator can pass every test on it and still fail on a real column. This instrument shares
no code with ``sem_camera_node`` (nor with ``sem_core.optics``) and differs from it on
purpose wherever a real column may:

- its own sample: particles of 0.2–4 µm radius (log-normal sizes, random brightness) on a
  1/f^1.6 background, drawn once on the frame's grid at twice its resolution;
- its own blur law: a uniform disc (geometric defocus, not a Gaussian) of diameter
  ``blur_scale`` × (A/W) × |Δz| — by default 1.3× what the nominal aperture gives, as a
  real aperture and its beam differ from their nominal values — convolved with a Gaussian
  probe, applied as an optical transfer function in Fourier space;
- its own noise: Poisson counts of ``electrons`` per pixel at unit yield, a Gaussian
  amplifier noise and an 8-bit converter with its own gain and offset;
- lens hysteresis: the focal plane follows the commanded WD through a play of
  ``hysteresis`` [m];
- its own command handling: a WD command is rounded to ``wd_resolution`` (the reported WD is
  the rounded value) and applied at the start of the next frame; a focus step maps to the WD
  linearly, ``step_size`` per step (about 54 µm, against ~10 µm of sem_camera_node's
  polynomial near 9.6 mm), WD ``wd_ref`` at step ``step_ref``;
- its own magnification and pixel size (×2000 and 0.25 µm at 256² by default: DOF about
  100 µm by the node's 4 px W/A), frames at ``frame_rate`` stamped mid-frame with a
  stamp-matched ``sem/state``; no ``sim/*`` topics.

Faults on request: ``frozen`` (commands are accepted and ignored), ``flat`` (no texture).
The hidden best focus is the parameter ``best_focus``: what the tests judge against.

  python -m sem_experiments.other_sem --ros-args -p best_focus:=0.0121 -p working_distance:=...
"""

from __future__ import annotations

import math
import sys
import threading

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from scipy.special import j1
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Int32

STATE_NAMES = ['working_distance', 'magnification', 'pixel_size', 'dwell_time', 'focus_step',
               'beam_current', 'aperture', 'width', 'height']


class OtherColumn:
    """The instrument without ROS: a sample, a lens with play, a detector."""

    def __init__(self, size=256, pixel_size=0.25e-6, aperture=100e-6, best_focus=12.1e-3,
                 working_distance=12.0e-3, blur_scale=1.3, probe_sigma=0.6, electrons=25.0,
                 amp_noise=2.0, hysteresis=3e-6, wd_resolution=0.5e-6, step_size=54e-6,
                 step_ref=1500, wd_ref=12.0e-3, flat=False, seed=11):
        self.size, self.pixel_size, self.aperture = size, pixel_size, aperture
        self.best_focus, self.blur_scale, self.probe_sigma = best_focus, blur_scale, probe_sigma
        self.electrons, self.amp_noise, self.hysteresis = electrons, amp_noise, hysteresis
        self.wd_resolution, self.step_size = wd_resolution, step_size
        self.step_ref, self.wd_ref = step_ref, wd_ref
        self.rng = np.random.default_rng(seed)
        self.yield_map = np.full((size, size), 0.5) if flat else self._sample(size, seed)
        self.spectrum = np.fft.rfft2(self.yield_map)
        fy = np.fft.fftfreq(size)[:, None]
        fx = np.fft.rfftfreq(size)[None, :]
        self.freq = np.hypot(fx, fy)                  # cycles per pixel
        self.wd = self.round(working_distance)        # the setting (reported)
        self.focus = self.wd                          # where the lens focuses (play)
        self.step = self.step_of(self.wd)

    @staticmethod
    def _sample(n: int, seed: int) -> np.ndarray:
        """Particles on a 1/f background, yield in [0.1, 1], drawn at 2× and averaged."""
        rng = np.random.default_rng(seed + 1000)
        m = 2 * n
        fy = np.fft.fftfreq(m)[:, None]
        fx = np.fft.fftfreq(m)[None, :]
        f = np.hypot(fx, fy)
        f[0, 0] = 1.0
        phase = np.exp(2j * np.pi * rng.random((m, m)))
        bg = np.real(np.fft.ifft2(phase / f ** 1.6))
        bg = (bg - bg.mean()) / (bg.std() + 1e-12)
        img = 0.3 + 0.06 * bg
        yy, xx = np.mgrid[0:m, 0:m]
        px = 0.125e-6                                  # the fine grid's pixel [m]
        for _ in range(260):
            r = float(np.clip(rng.lognormal(math.log(0.7e-6), 0.6), 0.2e-6, 4e-6)) / px
            cx, cy = rng.random(2) * m
            d2 = (xx - cx) ** 2 + (yy - cy) ** 2
            inside = np.clip(r - np.sqrt(d2) + 0.5, 0.0, 1.0)   # anti-aliased disc
            img += inside * float(rng.uniform(0.25, 0.6))
        img = img.reshape(n, 2, n, 2).mean(axis=(1, 3))
        return np.clip(img, 0.1, 1.0)

    # -- commands ------------------------------------------------------------------------

    def round(self, wd: float) -> float:
        return round(wd / self.wd_resolution) * self.wd_resolution

    def step_of(self, wd: float) -> float:
        return self.step_ref + (self.wd_ref - wd) / self.step_size

    def wd_of_step(self, step: int) -> float:
        return self.wd_ref - (step - self.step_ref) * self.step_size

    def set_wd(self, wd: float) -> None:
        self.wd = self.round(wd)
        self.step = self.step_of(self.wd)
        self._follow()

    def set_step(self, step: int) -> None:
        self.wd = self.round(self.wd_of_step(step))
        self.step = float(step)
        self._follow()

    def _follow(self) -> None:
        half = self.hysteresis / 2
        if self.wd > self.focus + half:
            self.focus = self.wd - half
        elif self.wd < self.focus - half:
            self.focus = self.wd + half

    # -- image ---------------------------------------------------------------------------

    def render(self) -> np.ndarray:
        dz = self.focus - self.best_focus
        d_px = self.blur_scale * self.aperture / self.wd * abs(dz) / self.pixel_size
        x = np.pi * d_px * self.freq
        with np.errstate(invalid='ignore', divide='ignore'):
            disc = np.where(x > 1e-9, 2.0 * j1(x) / np.where(x > 1e-9, x, 1.0), 1.0)
        probe = np.exp(-2.0 * (np.pi * self.probe_sigma * self.freq) ** 2)
        y = np.fft.irfft2(self.spectrum * disc * probe, s=self.yield_map.shape)
        counts = self.rng.poisson(np.clip(y, 0.0, None) * self.electrons)
        signal = counts * (180.0 / (self.electrons * 1.2)) + 20.0
        signal += self.rng.normal(0.0, self.amp_noise, signal.shape)
        return np.clip(np.round(signal), 0, 255).astype(np.uint8)


class OtherSemNode(Node):
    def __init__(self):
        super().__init__('other_sem')
        d = self.declare_parameter
        self.best = d('best_focus', 12.1e-3).value
        wd0 = d('working_distance', 12.0e-3).value
        self.size = d('size', 256).value
        self.magnification = d('magnification', 2000.0).value
        self.rate = d('frame_rate', 20.0).value
        self.frozen = d('frozen', False).value
        self.wd_min, self.wd_max = d('wd_min', 2e-3).value, d('wd_max', 40e-3).value
        self.column = OtherColumn(size=self.size, pixel_size=d('pixel_size', 0.25e-6).value,
                                  best_focus=self.best, working_distance=wd0,
                                  flat=d('flat', False).value, seed=d('seed', 11).value)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = self.create_publisher(Image, 'sem/image', qos)
        self.pub_state = self.create_publisher(JointState, 'sem/state', qos)
        self.create_subscription(Float64, 'sem/working_distance_cmd', self._on_wd, 10)
        self.create_subscription(Int32, 'sem/focus_step_cmd', self._on_step, 10)
        self.lock = threading.Lock()
        self.pending: list[tuple[str, float]] = []     # every command since the last frame
        self.frame_start = self.get_clock().now()
        self.create_timer(1.0 / self.rate, self._frame)

    def _on_wd(self, msg: Float64) -> None:
        if not (math.isfinite(msg.data) and self.wd_min <= msg.data <= self.wd_max):
            self.get_logger().error(f'WD {msg.data!r} refused')
            return
        if not self.frozen:
            with self.lock:
                self.pending.append(('wd', msg.data))

    def _on_step(self, msg: Int32) -> None:
        wd = self.column.wd_of_step(msg.data)
        if not (0 <= msg.data <= 4000 and self.wd_min <= wd <= self.wd_max):
            self.get_logger().error(f'focus step {msg.data} refused')
            return
        if not self.frozen:
            with self.lock:
                self.pending.append(('step', msg.data))

    def _frame(self) -> None:
        """The frame scanned since the last tick, then the next frame's settings."""
        now = self.get_clock().now()
        mid = Time(nanoseconds=(self.frame_start.nanoseconds + now.nanoseconds) // 2,
                   clock_type=now.clock_type)
        img = self.column.render()
        stamp = mid.to_msg()
        msg = Image(height=self.size, width=self.size, encoding='mono8', step=self.size,
                    is_bigendian=0, data=img.tobytes())
        msg.header.stamp, msg.header.frame_id = stamp, 'other_sem'
        c = self.column
        state = JointState(name=STATE_NAMES, position=[
            float(c.wd), float(self.magnification), float(c.pixel_size), 5e-7,
            float(c.step), 50e-12, float(c.aperture), float(self.size), float(self.size)])
        state.header = msg.header
        self.pub_state.publish(state)
        self.pub_image.publish(msg)
        with self.lock:
            pending, self.pending = self.pending, []
        for kind, value in pending[-8:]:              # in order: the lens crosses each
            (c.set_wd if kind == 'wd' else c.set_step)(value)
        self.frame_start = now


def main() -> int:
    from sem_ros.runner import install_stop_handlers  # the tests' stop convention only

    stop = install_stop_handlers()
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = OtherSemNode()
    try:
        while not stop.is_set() and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.02)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
