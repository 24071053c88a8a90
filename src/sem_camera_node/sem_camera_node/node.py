"""sem_camera_node: the SEM column as a ROS 2 node (a thin adapter over a backend).

Publishes every frame on ``sem/image`` with its column state on ``sem/state`` (same stamp: the
middle of the scan) and, for the simulator, the truth on ``sim/sem_truth``. Obeys
``sem/working_distance_cmd``, ``sem/focus_step_cmd`` and ``sem/stigmator_cmd`` between
frames, ``sem/degauss``, and renders the robot-held object at ``sim/tcp_pose``. Bad commands
are refused with one error line and change nothing.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Float64MultiArray, Int32
from std_srvs.srv import Trigger

from sem_camera_node.backends import BackendError, backend_names, create_backend
from sem_camera_node.backends.fibsem_backend import MANUFACTURERS as FIBSEM_MANUFACTURERS
from sem_camera_node.backends.sim import SimClock, SimSettings
from sem_camera_node.scene import SceneError, scene_names
from sem_core.image import bin_down, binning_for
from sem_core.optics import SCREEN_WIDTH, FocusStepScale
from sem_core.paths import shipped
from sem_core.transforms import Pose
from sem_ros.conversions import image_msg, stamp_ns
from sem_ros.params import Parameters, numbers
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher

STATE_NAMES = ['working_distance', 'magnification', 'pixel_size', 'dwell_time', 'focus_step',
               'beam_current', 'aperture', 'width', 'height', 'stigmator_x', 'stigmator_y']
WD_QUEUE = 8          # working-distance commands kept between two frames (the newest)
TRUTH_NAMES = ['best_focus_wd', 'object_depth', 'object_u', 'object_v', 'lens_wd',
               'drift_x', 'drift_y', 'astigmatism_x', 'astigmatism_y', 'stage_x', 'stage_y']
# Parameters the scan loop takes over between frames (the rest are fixed at start).
LIVE = ('magnification', 'dwell_time', 'width', 'height', 'beam_current', 'brightness',
        'contrast', 'noise', 'hysteresis', 'drift_rate', 'scan_jitter', 'collection',
        'line_flyback', 'bits', 'astigmatism_drift', 'stage_drift')


class RosSimClock(SimClock):
    """The node's ROS clock (system or /clock time) for the simulator; wakes on stop.

    Waits poll ROS time every ``poll`` s of wall time instead of blocking in rclpy's
    ``Clock.sleep_until``: under /clock, ROS time only advances while the executor spins, so
    a scan thread blocked there at shutdown (executor stopped) never woke, outlived the 1.5 s
    join and aborted the process as the context went ("terminate called without an active
    exception", a calibration experiment failing at its very end)."""

    poll = 0.002

    def __init__(self, node: Node, stop: threading.Event):
        self._clock = node.get_clock()
        self._stop = stop

    def now(self) -> float:
        return self._clock.now().nanoseconds * 1e-9

    def sleep_until(self, t: float) -> bool:
        target = int(t * 1e9)
        while not self._stop.is_set():
            if self._clock.now().nanoseconds >= target:
                return True
            self._stop.wait(self.poll)
        return False


class TcpPoses:
    """Recent /sim/tcp_pose messages; the pose at a time, interpolated, or extrapolated up
    to ``horizon`` s beyond the newest one from the last two (position only).

    A frame is rendered with the pose at its mid-scan time; when the newest pose is more than
    ``lag`` s older than that time or than now, whichever is earlier (late messages on a
    loaded machine), ``at`` waits up to ``max_wait`` s for a newer one, so that a robot that
    has stopped is not drawn where it was still moving. Poses of the future are not waited
    for (extrapolated), nor a robot silent for more than a second.
    """

    horizon = 0.2
    lag = 0.03
    max_wait = 0.15

    def __init__(self, now=None):
        self._buf: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=600)
        self._cond = threading.Condition()
        self._now = now or (lambda: math.inf)

    def add(self, t: float, p: np.ndarray, q: np.ndarray) -> None:
        with self._cond:
            self._buf.append((t, p, q))
            self._cond.notify_all()

    def at(self, t: float) -> Pose | None:
        with self._cond:
            due = min(t, self._now())
            if self._buf and self._buf[-1][0] + self.lag < due < self._buf[-1][0] + 1.0:
                self._cond.wait_for(lambda: self._buf[-1][0] + self.lag >= due,
                                    timeout=self.max_wait)
            buf = list(self._buf)
        if not buf:
            return None
        if t >= buf[-1][0] or len(buf) == 1:
            t1, p1, q1 = buf[-1]
            if len(buf) > 1 and buf[-2][0] < t1:
                t0, p0, _ = buf[-2]
                p1 = p1 + (p1 - p0) / (t1 - t0) * min(t - t1, self.horizon)
            return Pose.from_quat(p1, q1)
        if t <= buf[0][0]:
            return Pose.from_quat(buf[0][1], buf[0][2])
        times = [b[0] for b in buf]
        i = int(np.searchsorted(times, t))
        (t0, p0, q0), (t1, p1, q1) = buf[i - 1], buf[i]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        if np.dot(q0, q1) < 0:
            q1 = -q1
        q = (1 - f) * q0 + f * q1
        return Pose.from_quat((1 - f) * p0 + f * p1, q / np.linalg.norm(q))


class SemCameraNode(Node):
    def __init__(self):
        super().__init__('sem_camera_node')
        self.params = p = Parameters(self)
        backend = p.declare('backend', 'sim', 'microscope backend', choices=backend_names(),
                            read_only=True)
        scenes_dir = Path(p.declare('scenes_dir', '', 'directory of scene files '
                                    '(default: config/scenes, shipped with the package)',
                                    read_only=True) or shipped('config/scenes', 'sem_camera_node'))
        scenes = scene_names(scenes_dir)
        scene = p.declare('scene', 'sphere', 'simulated scene (config/scenes/<name>.yaml)',
                          choices=scenes, read_only=True)
        scene_args = p.declare('scene_args', '', 'scene arguments, "name=value;…" '
                               '(e.g. inclination=0.7887 for the inclined scene)',
                               read_only=True)
        instrument = p.declare('instrument', 'sem', 'simulated instrument: the SEM column, or '
                               'an optical microscope camera (weak perspective, the IBVS and '
                               'stereo papers)', choices=['sem', 'optical'], read_only=True)
        p.declare('magnification', 8300.0, 'magnification [-] (optical: total magnification '
                  'onto the sensor)', lo=0.1, hi=1e6)
        p.declare('dwell_time', 180e-9, 'pixel dwell time [s]', lo=25e-9, hi=1e-3)
        p.declare('width', 512, 'frame width [px]', lo=16, hi=4096)
        p.declare('height', 512, 'frame height [px]', lo=16, hi=4096)
        p.declare('bits', 8, 'bits per pixel: 8 (mono8) or 16 (mono16)', lo=8, hi=16, step=8)
        p.declare('beam_current', 100e-12, 'probe current [A]', lo=1e-13, hi=1e-6)
        p.declare('aperture', 100e-6, 'objective aperture diameter [m]', lo=1e-6, hi=1e-3,
                  read_only=True)
        wd0 = p.declare('working_distance', 9.6e-3, 'working distance at start [m]',
                        lo=1e-4, hi=0.1, read_only=True)
        # the lens-safety limits are fixed at start: a floor lowered at run time (to 0) let
        # a WD of 1 µm through, and one raised did not stop a command already queued
        p.declare('wd_min', 3e-3, 'lens-safety floor of the working distance [m]',
                  lo=0.0, hi=0.1, validate=p.below('wd_max'), read_only=True)
        p.declare('wd_max', 50e-3, 'largest working distance [m]', lo=0.0, hi=0.1,
                  validate=p.above('wd_min'), read_only=True)
        p.declare('screen_width', SCREEN_WIDTH, 'screen width defining the magnification [m]',
                  lo=1e-3, hi=10.0, read_only=True)
        p.declare('probe_diameter', 8e-9, 'in-focus probe diameter [m]', lo=0.0, hi=1e-6,
                  read_only=True)
        p.declare('brightness', 0.1, 'detector offset [fraction of full scale]', lo=-1.0, hi=1.0)
        p.declare('contrast', 0.2, 'detector gain [full scale per unit yield]', lo=0.0, hi=10.0)
        p.declare('collection', 0.5, 'fraction of emitted electrons detected', lo=1e-3, hi=1.0)
        p.declare('line_flyback', 20e-6, 'line flyback time [s]', lo=0.0, hi=1e-2)
        p.declare('hysteresis', 5e-6, 'objective-lens hysteresis play [m] (0: off)',
                  lo=0.0, hi=1e-3)
        p.declare('drift_rate', 1e-9, 'r.m.s. image drift speed [m/s] (0: off)', lo=0.0, hi=1e-5)
        p.declare('stage_drift', 2e-9, 'r.m.s. speed of the stage (sample and robot) drift in '
                  'the image plane [m/s] (0: off)', lo=0.0, hi=1e-5)
        p.declare('scan_jitter', 5e-9, 'r.m.s. scan-line jitter [m] (0: off)', lo=0.0, hi=1e-5)
        astig = p.declare('astigmatism', [0.0, 0.0], "the simulated column's own astigmatism "
                          'at start [m of focal difference] (0°/90°, 45°/135°; only '
                          '/sim/sem_truth shows it, with the stigmators added)',
                          read_only=True, validate=numbers(2))
        p.declare('astigmatism_drift', 0.0, 'r.m.s. speed of the drift of that astigmatism '
                  '[m/s] (0: off)', lo=0.0, hi=1e-5)
        stig_limit = p.declare('stigmator_limit', 50e-6, 'each stigmator command within ± '
                               'this [m of focal difference]', lo=0.0, hi=1e-2,
                               read_only=True)
        stig_scale = p.declare('fibsem_stigmator_scale', 0.0, "fibsem backend: the "
                               "microscope's stigmator units per metre of focal difference "
                               '(0: unknown, stigmator commands refused)', lo=0.0, hi=1e12,
                               read_only=True)
        p.declare('noise', True, 'shot noise on (false: noise-free frames)')
        p.declare('seed', 0, 'random seed of the simulator', read_only=True)
        base = p.declare('robot_base_pose', [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                         'robot base in the SEM frame [x, y, z (m), roll, pitch, yaw (rad)]',
                         read_only=True, validate=numbers(6))
        cam_pose = p.declare('camera_pose', [0.0] * 6, 'the camera in the SEM (world) frame '
                             '[x, y, z (m), roll, pitch, yaw (rad)]: a second microscope '
                             'looks along another axis', read_only=True, validate=numbers(6))
        pitch = p.declare('pixel_pitch', 9.9e-6, 'optical: sensor pixel pitch [m]', lo=1e-7,
                          hi=1e-3, read_only=True)
        na = p.declare('numerical_aperture', 0.035, 'optical: numerical aperture [-]',
                       lo=1e-3, hi=0.95, read_only=True)
        wavelength = p.declare('wavelength', 550e-9, 'optical: wavelength [m]', lo=1e-7,
                               hi=2e-6, read_only=True)
        kappa1 = p.declare('kappa1', 0.0, 'optical: radial distortion on the sensor [1/m²]',
                           lo=-1e6, hi=1e6, read_only=True)
        gnoise = p.declare('gaussian_noise', 2.0, 'optical: r.m.s. sensor noise [grey levels]',
                           lo=0.0, hi=100.0, read_only=True)
        rate = p.declare('frame_rate', 33.0, 'optical: camera frame rate [1/s]', lo=0.1,
                         hi=1000.0, read_only=True)
        p.declare('preview_rate', 10.0, "frames a second at most on sem/preview, the viewers' "
                  'copy of sem/image (0: no sem/preview; published only while it has a '
                  'subscriber)', lo=0.0, hi=100.0, read_only=True)
        p.declare('preview_max_side', 512, 'sem/preview binned down by a whole factor to this '
                  'longer side at most [px]', lo=16, hi=4096)
        p.declare('preview_delay', 0.02, 'wall time from a frame to its preview [s]: the '
                  'loops have the frame to themselves first', lo=0.0, hi=1.0)
        self.publish_truth = p.declare('publish_truth', True, 'publish /sim/sem_truth (sim only)')
        self.frame_id = p.declare('frame_id', 'sem_image', 'header.frame_id of images',
                                  read_only=True)
        manufacturer = p.declare('fibsem_manufacturer', '', 'fibsem backend: microscope '
                                 '(Thermo: AutoScript; Tescan: Tescan Automation SDK; Demo: '
                                 "fibsem's own simulated microscope)",
                                 choices=['', *FIBSEM_MANUFACTURERS], read_only=True)
        if backend == 'fibsem' and not manufacturer:
            raise StartupError('backend fibsem needs fibsem_manufacturer: '
                               + ', '.join(FIBSEM_MANUFACTURERS) + " (Demo is fibsem's "
                               'simulated microscope, used only when named)')
        ip_address = p.declare('fibsem_ip', '', 'fibsem backend: microscope address',
                               read_only=True)
        self.focus_scale = FocusStepScale()

        self.stop = threading.Event()
        self.tcp = TcpPoses(lambda: self.get_clock().now().nanoseconds * 1e-9)
        try:
            if backend == 'sim':
                args = dict(kv.split('=', 1) for kv in scene_args.split(';') if '=' in kv)
                settings = SimSettings(
                    scene_file=scenes_dir / f'{scene}.yaml', scene_args=args,
                    magnification=p['magnification'], working_distance=wd0,
                    beam_current=p['beam_current'], aperture=p['aperture'],
                    probe_diameter=p['probe_diameter'], screen_width=p['screen_width'],
                    seed=p['seed'], robot_base=Pose.from_xyz_rpy(base[:3], base[3:]),
                    focus_scale=self.focus_scale,
                    camera_pose=Pose.from_xyz_rpy(cam_pose[:3], cam_pose[3:]),
                    instrument=instrument, pixel_pitch=pitch, numerical_aperture=na,
                    wavelength=wavelength, kappa1=kappa1, gaussian_noise=gnoise,
                    frame_period=1.0 / rate, astigmatism=(astig[0], astig[1]),
                    stigmator_limit=stig_limit)
                self._apply_live(settings, p.values)
                self.backend = create_backend('sim', settings=settings,
                                              clock=RosSimClock(self, self.stop),
                                              tcp_pose=self.tcp.at)
            else:
                self.backend = create_backend(
                    backend, manufacturer=manufacturer, ip_address=ip_address,
                    screen_width=p['screen_width'], aperture=p['aperture'],
                    magnification=p['magnification'], stigmator_scale=stig_scale)
                self.backend.set_working_distance(wd0)
        except (BackendError, SceneError) as exc:
            raise StartupError(str(exc)) from None
        self.caps = self.backend.capabilities()
        self.sim_settings = settings if backend == 'sim' else None
        if not self.params['wd_min'] <= wd0 <= self.params['wd_max']:
            raise StartupError(f'working_distance {wd0} m outside [wd_min, wd_max] = '
                               f'[{p["wd_min"]}, {p["wd_max"]}] m')

        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = self.create_publisher(Image, 'sem/image', qos)
        self.pub_state = self.create_publisher(JointState, 'sem/state', qos)
        self.pub_preview = (self.create_publisher(Image, 'sem/preview', qos)
                            if p['preview_rate'] > 0 else None)
        self.pub_truth = (self.create_publisher(JointState, 'sim/sem_truth', qos)
                          if self.caps.truth else None)
        self.status = StatusPublisher(self, 'sem/status', hardware_id=self.caps.name)
        self.create_subscription(Float64, 'sem/working_distance_cmd', self._on_wd, 10)
        self.create_subscription(Int32, 'sem/focus_step_cmd', self._on_step, 10)
        self.create_subscription(Float64MultiArray, 'sem/stigmator_cmd', self._on_stigmator,
                                 10)
        # Absolute: one robot in the chamber, seen by cameras in any namespace.
        self.create_subscription(PoseStamped, '/sim/tcp_pose', self._on_tcp, 50)
        self.create_service(Trigger, 'sem/degauss', self._on_degauss)
        self.params.on_change(self._on_params)

        self._lock = threading.Lock()
        # working distances commanded since the last frame, applied in order between frames
        # (a lens crosses each one: approaching a WD from below by way of a lower one costs
        # no frame); at most WD_QUEUE, the oldest dropped beyond
        self._pending_wd: list[float] = []
        self._pending_stig: tuple[float, float] | None = None
        self._pending_params: dict = {}
        self._degauss = False
        self._last_step: int | None = None
        self.frames = 0
        self.tcp_poses = 0                  # /sim/tcp_pose messages taken (0: the scene's pose)
        self.refused = 0
        # the scene is the simulator's; another backend images what is in the chamber
        self.status.publish('starting', backend=self.caps.name,
                            **({'scene': scene} if backend == 'sim' else
                               {'manufacturer': manufacturer}))
        self.get_logger().info(f'{self.caps.name} {instrument}: scene {scene}, '
                               f'×{p["magnification"]:g}, '
                               f'{p["width"]}×{p["height"]} px, WD {wd0 * 1e3:.3f} mm')
        self._publishing = threading.Lock()
        self._preview_cv = threading.Condition()
        self._preview_next: tuple | None = None     # (image, encoding, stamp, wall time due)
        self._preview_last = -math.inf              # wall time of the last frame offered
        self.previews = 0
        self._preview_thread = threading.Thread(target=self._preview_loop, name='preview',
                                                daemon=True)
        self._preview_thread.start()
        self._thread = threading.Thread(target=self._scan_loop, name='scan', daemon=True)
        self._thread.start()

    # -- validation ----------------------------------------------------------------------

    def _refuse(self, what: str) -> None:
        self.refused += 1
        self.get_logger().error(what)
        self.status.publish(refused=self.refused)

    # -- commands ------------------------------------------------------------------------

    def _wd_limits(self) -> tuple[float, float]:
        return self.params['wd_min'], self.params['wd_max']

    def _on_wd(self, msg: Float64) -> None:
        wd = msg.data
        lo, hi = self._wd_limits()
        if not math.isfinite(wd) or not lo <= wd <= hi:
            self._refuse(f'refused working distance {wd!r} m: outside [wd_min, wd_max] = '
                         f'[{lo}, {hi}] m; the working distance stays where it is')
            return
        with self._lock:
            self._queue_wd(wd)
            self._last_step = None

    def _on_step(self, msg: Int32) -> None:
        step = msg.data
        scale = self.focus_scale
        if not 0 <= step <= scale.steps:
            self._refuse(f'refused focus step {step}: outside [0, {scale.steps}]')
            return
        wd = scale.wd(step)
        lo, hi = self._wd_limits()
        if not lo <= wd <= hi:
            self._refuse(f'refused focus step {step}: its working distance {wd} m is outside '
                         f'[wd_min, wd_max] = [{lo}, {hi}] m')
            return
        with self._lock:
            self._queue_wd(wd)
            self._last_step = step

    def _queue_wd(self, wd: float) -> None:
        self._pending_wd = [*self._pending_wd, wd][-WD_QUEUE:]

    def _on_stigmator(self, msg: Float64MultiArray) -> None:
        values = list(msg.data)
        lim = self.params['stigmator_limit']
        if not self.caps.stigmator:
            self._refuse(f'refused stigmator {values}: the {self.caps.name} backend has no '
                         'stigmator it can set')
            return
        if len(values) != 2:
            self._refuse(f'refused stigmator {values}: {len(values)} values, expected 2 '
                         '(stigmator_x, stigmator_y) [m]')
            return
        for name, val in zip(('stigmator_x', 'stigmator_y'), values, strict=True):
            if not (math.isfinite(val) and abs(val) <= lim):
                self._refuse(f'refused stigmator {values}: {name} {val!r} m is outside '
                             f'±stigmator_limit = ±{lim} m; the stigmators stay where they are')
                return
        with self._lock:
            self._pending_stig = (values[0], values[1])

    def _on_tcp(self, msg: PoseStamped) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        pos = np.array([p.x, p.y, p.z])
        quat = np.array([o.x, o.y, o.z, o.w])
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))
                and np.linalg.norm(quat) > 1e-6):
            self._refuse('refused /sim/tcp_pose with a non-finite position or quaternion')
            return
        self.tcp.add(stamp_ns(msg.header.stamp) * 1e-9, pos, quat / np.linalg.norm(quat))
        self.tcp_poses += 1

    def _on_degauss(self, request, response):
        if not self.caps.degauss:
            response.success, response.message = False, f'{self.caps.name}: no degauss'
            return response
        with self._lock:
            self._degauss = True
        response.success, response.message = True, 'lens degaussed before the next frame'
        return response

    def _on_params(self, changed: dict) -> None:
        with self._lock:
            self._pending_params.update({k: v for k, v in changed.items() if k in LIVE})

    @staticmethod
    def _apply_live(settings: SimSettings, values: dict) -> None:
        for key in ('beam_current', 'brightness', 'contrast', 'noise', 'hysteresis',
                    'drift_rate', 'scan_jitter', 'collection', 'line_flyback', 'bits',
                    'astigmatism_drift', 'stage_drift'):
            if key in values:
                setattr(settings, key, values[key])

    # -- scanning ------------------------------------------------------------------------

    def _between_frames(self) -> None:
        with self._lock:
            wds, self._pending_wd = self._pending_wd, []
            stig, self._pending_stig = self._pending_stig, None
            changed, self._pending_params = self._pending_params, {}
            degauss, self._degauss = self._degauss, False
        try:
            for wd in wds:
                self.backend.set_working_distance(wd)
            if stig is not None:
                self.backend.set_stigmator(*stig)
            if degauss:
                self.backend.degauss()
            if 'magnification' in changed:
                self.backend.set_magnification(changed['magnification'])
        except BackendError as exc:
            self._refuse(f'microscope refused: {exc}')
        if self.sim_settings is not None and changed:
            self._apply_live(self.sim_settings, changed)

    def _scan_loop(self) -> None:
        log = self.get_logger()
        while not self.stop.is_set():
            self._between_frames()
            p = self.params.values
            try:
                acq = self.backend.acquire(p['width'], p['height'], p['dwell_time'])
            except BackendError as exc:
                if self.stop.is_set():
                    break
                log.error(f'acquisition failed: {exc}', throttle_duration_sec=5.0)
                self.status.publish(f'failed: {exc}', level='error')
                time.sleep(0.5)
                continue
            except Exception as exc:
                if self.stop.is_set():
                    break
                log.error(f'acquisition error: {exc!r}', throttle_duration_sec=5.0)
                time.sleep(0.5)
                continue
            with self._publishing:                 # never while shutdown() runs
                if self.stop.is_set():
                    break
                self._publish(acq)

    def _publish(self, acq) -> None:
        stamp = Time(nanoseconds=int(round(acq.stamp * 1e9))).to_msg()
        encoding = 'mono16' if acq.image.dtype == np.uint16 else 'mono8'
        self.pub_image.publish(image_msg(acq.image, encoding, stamp, self.frame_id))
        s = acq.state
        step = float(self._last_step) if self._last_step is not None else s.focus_step
        h, w = acq.image.shape
        state = JointState(name=STATE_NAMES, position=[
            s.working_distance, s.magnification, s.pixel_size, s.dwell_time, step,
            s.beam_current, s.aperture, float(w), float(h), s.stigmator_x, s.stigmator_y])
        state.header.stamp = stamp
        state.header.frame_id = self.frame_id
        self.pub_state.publish(state)
        if self.pub_truth is not None and acq.truth is not None and self.params['publish_truth']:
            truth = JointState(name=TRUTH_NAMES,
                               position=[float(acq.truth[k]) for k in TRUTH_NAMES])
            truth.header = state.header
            self.pub_truth.publish(truth)
        self.frames += 1
        self._offer_preview(acq.image, encoding, stamp)
        self.status.publish('scanning', frames=self.frames, frame_period=acq.period,
                            working_distance=s.working_distance,
                            magnification=s.magnification, pixel_size=s.pixel_size,
                            dwell_time=s.dwell_time, refused=self.refused,
                            render_ms=1e3 * sum(acq.timings.values()),
                            tcp_poses=self.tcp_poses, previews=self.previews)

    # -- the viewers' preview ------------------------------------------------------------

    def _offer_preview(self, image: np.ndarray, encoding: str, stamp) -> None:
        """Hand a frame to the preview thread when a preview is due and somebody reads it."""
        rate = self.params['preview_rate']
        now = time.monotonic()
        # 0.9: a frame a little early still counts (frames every 57 ms and 10 /s: every other)
        if self.pub_preview is None or now - self._preview_last < 0.9 / rate:
            return
        if self.pub_preview.get_subscription_count() == 0:
            return
        self._preview_last = now
        with self._preview_cv:
            self._preview_next = (image, encoding, stamp, now + self.params['preview_delay'])
            self._preview_cv.notify()

    def _preview_loop(self) -> None:
        """``sem/preview``: a frame binned down to ``preview_max_side``, with the frame's own
        header, published ``preview_delay`` after the frame (when the loops have done with
        it, so that the viewers' reading does not compete with theirs)."""
        while not self.stop.is_set():
            with self._preview_cv:
                if self._preview_next is None:
                    self._preview_cv.wait(0.5)
                item, self._preview_next = self._preview_next, None
            if item is None:
                continue
            image, encoding, stamp, due = item
            if self.stop.wait(max(0.0, due - time.monotonic())):
                break
            h, w = image.shape
            small = bin_down(image, binning_for(w, h, self.params['preview_max_side']))
            with self._publishing:
                if self.stop.is_set():
                    break
                self.pub_preview.publish(image_msg(small, encoding, stamp, self.frame_id))
                self.previews += 1

    def shutdown(self) -> None:
        with self._publishing:        # a frame being published is finished, no other starts
            self.stop.set()
        with self._preview_cv:
            self._preview_cv.notify()
        self._preview_thread.join(timeout=1.0)
        self.backend.abort()
        self._thread.join(timeout=1.5)
        if self._thread.is_alive():   # still rendering: it publishes nothing more (stop is set)
            self.get_logger().warning('the scan thread is still rendering; not waiting for it')
        self.backend.close()


def main() -> int:
    return run_node(SemCameraNode)


if __name__ == '__main__':
    sys.exit(main())
