"""autofocus_node: autofocus and depth from focus, closed through the SEM contract only.

Reads ``sem/image`` with its ``sem/state`` (paired by stamp) and commands
``sem/working_distance_cmd`` or ``sem/focus_step_cmd``; never reads ``sim/*``. Services:
``autofocus/run`` (one autofocus with the current ``method``; with ``method: servo`` and an
``roi``, the paper's two phases: a global initialization, then the execution phase in the ROI
from the κ-rule step with the gain ×``execution_gain``, restarted when the ROI changes),
``autofocus/track`` (Adam tracking in the ROI, depth every frame), ``autofocus/cancel`` and
``autofocus/topography`` (depth map, step heights and inclination from one focus sweep) and
``autofocus/stigmate`` (both stigmators on ``sem/stigmator_cmd`` and the focus from pairs of
frames, ``autofocus_node.stigmation``).
Publishes ``autofocus/depth`` (Range, the in-focus WD, stamped with its frame), while
tracking ``autofocus/depth_fit`` (the same from a parabola through the last samples: less
noisy, lagging),
``autofocus/depth_map`` (32FC1, metres) and ``autofocus/status`` every frame.

Every job ends whatever the instrument does: a frame counts for a command once its state
shows the commanded WD, or the instrument's own rounding of it on a frame scanned after the
command (the laws work on the WD that ``sem/state`` reports); a command the instrument does
not apply fails the job after ``command_patience`` frames; ``timeout`` (ROS time from the
call) and ``max_frames`` (every frame that arrives) are checked on every frame and by a timer
between frames. The status keeps a job's outcome (``converged``, ``failed: …``,
``cancelled`` with its values) until the next job starts.
"""

from __future__ import annotations

import math
import sys
from collections import deque

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, Range
from std_msgs.msg import Float64, Float64MultiArray, Int32
from std_srvs.srv import SetBool, Trigger

from autofocus_node.depth import TopographySweep
from autofocus_node.job import Admit, Command, CommandGate, FocusJob, RunLimits
from autofocus_node.laws import LAWS, AdamLaw, FocusContext, Sample, ServoLaw, tracking_peak
from autofocus_node.sharpness import MEASURES, RoiError, check_roi, crop, sharpness
from autofocus_node.stigmation import StigmationJob
from sem_core.optics import FocusStepScale, depth_of_field_of_pixel, semi_angle
from sem_interfaces.action import Autofocus, Stigmate, Topography
from sem_ros.actions import JobAction, Refused, serve_trigger
from sem_ros.conversions import image_msg
from sem_ros.frames import Frame, FrameSync
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher

FRAME_SILENCE = 2.0        # s of ROS time without frames after which tracking reports it


class AutofocusNode(Node):
    def __init__(self):
        super().__init__('autofocus_node')
        self.frame_size: tuple[int, int] | None = None     # (w, h) of the last valid frame
        self.params = p = Parameters(self)
        p.declare('method', 'model', 'focus law of autofocus/run (model: the one that works '
                  'on every SEM measured; servo: the autofocus paper\'s law)',
                  choices=list(LAWS))
        p.declare('sharpness', 'normalized_variance', 'focus measure of autofocus/run',
                  choices=list(MEASURES))
        p.declare('track_sharpness', 'brenner', 'focus measure of tracking (a high-pass '
                  'measure peaks more sharply near focus)', choices=list(MEASURES))
        p.declare('roi', [0, 0, 0, 0], 'region of interest [x, y, w, h] px (all 0: whole frame)',
                  validate=self._check_roi)
        p.declare('wd_min', 3e-3, 'smallest working distance commanded [m]', lo=0.0, hi=0.1,
                  validate=p.below('wd_max'))
        p.declare('wd_max', 50e-3, 'largest working distance commanded [m]', lo=0.0, hi=0.1,
                  validate=p.above('wd_min'))
        p.declare('max_wd_step', 2e-3, 'largest working-distance change per frame [m]',
                  lo=1e-7, hi=0.05)
        p.declare('timeout', 120.0, 'time-out of one job [s of ROS time from the call]',
                  lo=0.1, hi=3600.0)
        p.declare('max_frames', 2500, 'frame budget of one run or sweep: every frame that '
                  'arrives counts, used or not', lo=3, hi=100000)
        p.declare('wd_tolerance', 1e-6, 'a frame scanned after a command whose state shows a '
                  'WD this close to it counts as at the command (the instrument\'s rounding) '
                  '[m]', lo=0.0, hi=1e-3)
        p.declare('command_patience', 3, 'frames scanned after a command that show another '
                  'WD before the job fails (the instrument did not apply it) …', lo=1, hi=100)
        p.declare('command_patience_s', 0.5, '… and the command at least this old [s of ROS '
                  'time]', lo=0.0, hi=60.0)
        p.declare('approach_margin', 20e-6, 'final approach from below by at least [m]',
                  lo=0.0, hi=1e-3)
        p.declare('prominence', 0.03, 'relative height of a peak over its sides', lo=0.0,
                  hi=1.0)
        p.declare('servo_alpha', 20.0, 'servo gain α [focus steps]', lo=0.1, hi=5000.0)
        p.declare('servo_threshold', -0.01, 'secondary-task stop threshold', lo=-10.0, hi=0.0)
        p.declare('servo_reversal_gain', 0.5, 'servo: α is multiplied by this at every '
                  'reversal of direction (1: the paper\'s law; below 1 it stops on columns '
                  'whose sharpness rises less than the paper\'s ~17×)', lo=0.05, hi=1.0)
        p.declare('execution_gain', 5.0, 'gain factor of the execution phase', lo=0.1, hi=100.0)
        p.declare('use_focus_steps', False, 'servo and search command focus steps on '
                  'sem/focus_step_cmd (only where the instrument maps steps as the node\'s '
                  'focus-step scale does); false: the working distance of each step')
        p.declare('adam_alpha', 1e-5, 'Adam learning rate [m]', lo=1e-9, hi=1e-2)
        p.declare('adam_beta1', 0.6, 'Adam first-moment decay', lo=0.0, hi=0.999)
        p.declare('adam_beta2', 0.6, 'Adam second-moment decay', lo=0.0, hi=0.999)
        p.declare('adam_delta', 1e-5, 'Adam initial displacement [m]', lo=1e-9, hi=1e-2)
        p.declare('track_dither', 0.3, 'tracking: probe WD alternately ±dither around the '
                  'estimate [DOF] (0: the paper\'s Algorithm 1)', lo=0.0, hi=5.0)
        p.declare('track_alpha', 0.25, 'tracking: Adam step α [DOF]', lo=0.001, hi=10.0)
        p.declare('track_fit_samples', 10, 'tracking: autofocus/depth_fit is the peak of a '
                  'parabola through this many samples (0: not published)', lo=0, hi=200)
        p.declare('track_fit_pull', 0.0, 'tracking: after each step the estimate moves this '
                  'fraction of the way to the depth fit, so that the probes straddle the '
                  'fitted peak (0: Adam alone)', lo=0.0, hi=1.0)
        p.declare('track_fit_all_frames', False, 'tracking: the depth fit also takes the '
                  'frames the tracker skips (scanned before its last WD command applied, at '
                  'the WD their sem/state gives): twice the samples in the same time')
        p.declare('search_steps', [100, 20, 1], 'coarse-to-fine step sizes [focus steps]',
                  validate=_positive_integers)
        p.declare('search_half_range', 500, 'coarse sweep half range [focus steps]', lo=1,
                  hi=4000)
        p.declare('model_probe', 8.0, 'first probes of the model law [DOF]', lo=0.1, hi=100.0)
        p.declare('model_max_jump', 40.0, 'largest model jump [DOF]', lo=1.0, hi=500.0)
        p.declare('pair_probe', 3.0, 'the pair law\'s probe below the start [DOF]', lo=0.5,
                  hi=50.0)
        p.declare('pair_tolerance', 0.125, 'the pair law stops when a focus pair\'s estimate '
                  'lies within twice this of the pair\'s centre [DOF]', lo=0.01, hi=2.0)
        p.declare('stigmation_half', 1.0, 'stigmation: a pair\'s frames lie 2·half DOF apart '
                  '[DOF]', lo=0.25, hi=5.0)
        p.declare('stigmation_tolerance', 0.1, 'stigmation stops when a check pair measures '
                  'at most this residual astigmatism [DOF]', lo=0.01, hi=2.0)
        p.declare('stigmation_max_pairs', 4, 'stigmation fails after this many pairs without '
                  'settling (two to measure, then checks)', lo=3, hi=20)
        p.declare('stigmator_limit', 50e-6, 'stigmation keeps each stigmator within ± this '
                  '[m of focal difference]', lo=1e-9, hi=1e-2)
        p.declare('stigmator_tolerance', 1e-9, 'a frame counts for a stigmator command when '
                  'its state shows values this close to it (the instrument\'s rounding) [m]',
                  lo=0.0, hi=1e-5)
        p.declare('topography_window', [64, 64], 'topography window [w, h] px')
        p.declare('topography_range', [0.0, 0.0], 'topography WD range [lo, hi] m '
                  '(0, 0: ±topography_half_range around the current WD)')
        p.declare('topography_half_range', 100e-6, 'topography half range [m]', lo=1e-7,
                  hi=0.02)
        p.declare('topography_step', 0.0, 'topography WD step [m] (0: DOF/3)', lo=0.0, hi=1e-2)
        self.params.on_change(self._on_params)
        self.scale = FocusStepScale()

        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self._warn = RateLimitedLog(self.get_logger().warning)   # one per kind every 10 s
        self.sync = FrameSync(self._frame, self._warn,
                              required=('working_distance', 'pixel_size', 'aperture',
                                        'magnification'))
        self.create_subscription(Image, 'sem/image', self.sync.image, qos)
        self.create_subscription(JointState, 'sem/state', self.sync.state, qos)
        self.pub_wd = self.create_publisher(Float64, 'sem/working_distance_cmd', 10)
        self.pub_step = self.create_publisher(Int32, 'sem/focus_step_cmd', 10)
        self.pub_stig = self.create_publisher(Float64MultiArray, 'sem/stigmator_cmd', 10)
        self.pub_depth = self.create_publisher(Range, 'autofocus/depth', 10)
        self.pub_depth_fit = self.create_publisher(Range, 'autofocus/depth_fit', 10)
        self.pub_map = self.create_publisher(Image, 'autofocus/depth_map', 2)
        self.status = StatusPublisher(self, 'autofocus/status')
        self.create_service(Trigger, 'autofocus/run', self._on_run)
        self.create_service(SetBool, 'autofocus/track', self._on_track)
        self.create_service(Trigger, 'autofocus/cancel', self._on_cancel)
        self.create_service(Trigger, 'autofocus/topography', self._on_topography)
        self.create_service(Trigger, 'autofocus/stigmate', self._on_stigmate)
        # the same jobs as actions (goal, feedback every frame, result, cancel)
        cancel = lambda: self._cancel('cancelled')                       # noqa: E731
        self.actions = [
            JobAction(self, Autofocus, 'autofocus/run', self.status,
                      start=lambda goal: self._start_run(goal.method), cancel=cancel,
                      running=('running',), succeeded=('converged',),
                      result_renames={'working_distance': 'result'}),
            JobAction(self, Topography, 'autofocus/topography', self.status,
                      start=lambda goal: self._start_topography(), cancel=cancel,
                      running=('running',), succeeded=('converged',)),
            JobAction(self, Stigmate, 'autofocus/stigmate', self.status,
                      start=lambda goal: self._start_stigmate(), cancel=cancel,
                      running=('running',), succeeded=('converged',),
                      result_renames={'working_distance': 'result'}),
        ]

        self.wd: float | None = None                 # working distance of the last frame
        self.mode = 'idle'                           # idle, run, track, topography
        self.job: FocusJob | None = None
        self.gate = CommandGate(p['wd_tolerance'], p['command_patience'],
                                p['command_patience_s'], p['stigmator_tolerance'])
        self.limits: RunLimits | None = None         # time-out and frame budget of the job
        self.start_wd: float | None = None           # where the job started (restored)
        self.start_stig: tuple[float, float] | None = None   # … its stigmators (restored)
        self.stamps: deque[float] = deque(maxlen=9)  # recent frame stamps (the period)
        self.tracker: AdamLaw | None = None
        self.sweep: TopographySweep | None = None
        self.fit_samples: list[Sample] | None = None   # tracking: the depth fit's samples
        self.phase = ''
        self.init_law: ServoLaw | None = None        # the last initialization phase
        self.last_sharpness = math.nan
        self.frames = 0
        self.jobs = 0                                # jobs started (the status' `job`)
        self.method = p['method']                    # the law of the running (or last) run
        self.last_state: dict = {}
        self.status.publish('idle', method=p['method'], phase='', frames=0, job=0,
                            sharpness=math.nan, working_distance=math.nan, result=math.nan)
        self.create_timer(0.2, self._tick)

    # -- parameters ----------------------------------------------------------------------

    def _check_roi(self, value) -> str | None:
        if len(value) != 4:
            return 'needs [x, y, w, h]'
        if not any(value):
            return None
        if self.frame_size is not None:
            w, h = self.frame_size
            try:
                check_roi(value, w, h)
            except RoiError as exc:
                return str(exc)
        elif value[2] < 3 or value[3] < 3 or value[0] < 0 or value[1] < 0:
            return f'roi {list(value)} is not a window'
        return None

    def _on_params(self, changed: dict) -> None:
        if {'wd_tolerance', 'command_patience', 'command_patience_s',
                'stigmator_tolerance'} & set(changed):
            self.gate.stigmator_tolerance = self.params['stigmator_tolerance']
            self.gate.tolerance = self.params['wd_tolerance']
            self.gate.patience = self.params['command_patience']
            self.gate.patience_s = self.params['command_patience_s']
        if 'roi' in changed and self.mode in ('track', 'run') and self.phase == 'execution':
            self.get_logger().info('ROI changed: the execution phase restarts')
            self._restart_execution()

    @property
    def roi(self) -> list[int] | None:
        roi = list(self.params['roi'])
        return roi if any(roi) else None

    def _ctx(self, state: dict) -> FocusContext | None:
        px, wd, ap = state['pixel_size'], state['working_distance'], state['aperture']
        if not (px > 0 and wd > 0 and ap > 0):
            return None
        return FocusContext(depth_of_field_of_pixel(px, wd, ap), self.params['wd_min'],
                            self.params['wd_max'], self.scale, pixel_size=px,
                            semi_angle=semi_angle(ap, wd))

    # -- frames --------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _scan_start(self, t: float) -> float:
        """When the frame stamped ``t`` (mid-scan) started: half a frame period earlier (the
        median interval of recent stamps; the scan itself is no longer)."""
        s = self.stamps
        period = float(np.median(np.diff(np.array(s)))) if len(s) >= 3 else 0.0
        return t - 0.5 * max(period, 0.0)

    def _frame(self, frame: Frame) -> None:
        img, state, arr = frame.msg, frame.state, frame.image
        self.frame_size = (img.width, img.height)
        self.wd = state['working_distance']
        self.last_state = state
        self.frames += 1
        t = frame.t
        if not self.stamps or t > self.stamps[-1]:
            self.stamps.append(t)
        elif t < self.stamps[-1] - 1.0:             # time started again (a new sim clock)
            self.stamps.clear()
            self.stamps.append(t)
        if self.mode == 'idle':            # the focus measure still shown, of every frame
            try:
                self.last_sharpness = sharpness(arr, self.params['sharpness'], self.roi)
            except RoiError:
                self.last_sharpness = math.nan
            self._report(None, state)      # the last outcome stays the message
            return
        if self.limits is not None:
            reason = self.limits.frame(self._now())
            if reason is not None:
                self._abort(f'failed: {reason}', state)
                return
        verdict = self.gate.admit(self.wd, state.get('focus_step'), self._scan_start(t),
                                  self._now(), _stigmators(state))
        if verdict is Admit.REFUSED and self.gate.resends == 0:
            # once: the command may have gone to a camera that was restarted since
            self._warn('resend', f'{self.gate.reason}; sent again once')
            self._publish_command(self.gate.command)
            self.gate.resend(self._now())
            verdict = Admit.WAIT
        if verdict is Admit.REFUSED:
            self._abort(f'failed: {self.gate.reason} (also when sent again)', state)
            return
        if verdict is Admit.WAIT:
            if self.mode == 'track' and self.tracker is not None \
                    and self.params['track_fit_all_frames']:
                self._fit_frame(arr, state, img)        # a sample at its own WD all the same
            else:
                self._report('running' if self.mode != 'track' else 'tracking', state)
            return
        ctx = self._ctx(state)
        if ctx is None:
            self._abort(f'failed: the state gives no depth of field (pixel_size '
                        f'{state["pixel_size"]!r}, working_distance '
                        f'{state["working_distance"]!r}, aperture {state["aperture"]!r} '
                        'must be positive)', state)
            return
        roi = None if (self.mode == 'run' and self.phase == 'initialization') else self.roi
        try:
            if self.mode == 'topography':
                self._topography_frame(arr, state, img, ctx)
                return
            measure = self.params['track_sharpness' if self.mode == 'track' else 'sharpness']
            s = sharpness(arr, measure, roi)
        except RoiError as exc:
            self._abort(f'failed: {exc}', state)
            return
        self.last_sharpness = s
        # the pair law and stigmation fit the frames' spectra: their samples carry the ROI
        # (or the frame)
        pairs = self.mode == 'stigmate' or (self.mode == 'run'
                                             and LAWS[self.method].uses_images)
        sample = Sample(self.wd, s, state.get('focus_step'), crop(arr, roi) if pairs else None)
        if self.mode == 'track':
            self._track_frame(sample, state, img, ctx)
        elif self.mode == 'stigmate':
            self._stigmate_frame(sample, state, img, ctx)
        else:
            self._run_frame(sample, state, img, ctx)

    def _tick(self) -> None:
        """Between frames: a job whose time is up ends even when no frame comes."""
        if self.mode == 'idle':
            return
        now = self._now()
        if self.limits is not None:
            reason = self.limits.expired(now)
            if reason is not None:
                self._abort(f'failed: {reason}', self.last_state)
                return
        if self.mode == 'track' and self.stamps and now - self.stamps[-1] > FRAME_SILENCE:
            self.status.publish('tracking', 'warn', frame_age=now - self.stamps[-1])
            self._warn('silence', f'tracking: no frame for {now - self.stamps[-1]:.1f} s')

    # -- runs ----------------------------------------------------------------------------

    def _make_law(self, name: str, ctx: FocusContext, **extra):
        p = self.params.values
        if name == 'servo':
            return ServoLaw(ctx, alpha=p['servo_alpha'], threshold=p['servo_threshold'],
                            prominence=p['prominence'],
                            reversal_gain=p['servo_reversal_gain'], **extra)
        if name == 'adam':
            return AdamLaw(ctx, p['adam_alpha'], p['adam_beta1'], p['adam_beta2'],
                           p['adam_delta'], prominence=p['prominence'], **extra)
        if name == 'search':
            return LAWS['search'](ctx, tuple(int(v) for v in p['search_steps']),
                                  int(p['search_half_range']), p['prominence'])
        if name == 'pair':
            return LAWS['pair'](ctx, probe=p['pair_probe'], tolerance=p['pair_tolerance'],
                                margin=p['approach_margin'],
                                coarse=lambda c: self._make_law('model', c))
        return LAWS['model'](ctx, probe=p['model_probe'], max_jump=p['model_max_jump'],
                             prominence=p['prominence'])

    def _new_job(self, law, start_wd: float, t: float) -> FocusJob:
        p = self.params.values
        # the run's own time-out and frame budget are RunLimits'; the job's are not reached
        return FocusJob(law, law.ctx, start_wd, t, math.inf, p['max_wd_step'],
                        p['approach_margin'])

    def _run_frame(self, sample: Sample, state: dict, img: Image, ctx: FocusContext) -> None:
        t = self._now()
        if self.job is None:                       # first valid frame of a new run
            if self.start_wd is None:
                self.start_wd = sample.wd
            self.job = self._make_first_job(ctx, sample, t)
            cmd = self.job.begin(sample)
        else:
            cmd = self.job.on_sample(sample, t)
        job = self.job
        if cmd is not None and job.phase != 'return':
            self._send(cmd)
            self._report('running', state)
            return
        if cmd is not None:                        # the law failed: back to the start
            self._send(cmd)
        self.gate.clear()
        if job.status == 'converged':
            if isinstance(job.law, ServoLaw) and self.phase == 'initialization':
                self.init_law = job.law
            self._publish_depth(job.result, img)
            if self.phase == 'initialization' and self.roi and \
                    self.method == 'servo':
                self.get_logger().info(f'initialization converged at {job.result * 1e3:.4f} '
                                       f'mm in {job.frames} frames; execution phase in the ROI')
                self._restart_execution()
                return
            self.get_logger().info(f'{job.law.name} converged at {job.result * 1e3:.4f} mm '
                                   f'in {job.frames} frames')
            self._finish('converged', state, frames=job.frames, result=job.result)
            return
        self._abort(job.status, state, restore=False)

    def _stigmate_frame(self, sample: Sample, state: dict, img: Image,
                        ctx: FocusContext) -> None:
        t = self._now()
        job = self.job
        if job is None:                            # first valid frame of a new job
            stig = _stigmators(state)
            if stig is None:
                self._abort('failed: the instrument reports no stigmators (sem/state has no '
                            'finite stigmator_x, stigmator_y): nothing to stigmate', state)
                return
            p = self.params
            self.start_wd, self.start_stig = sample.wd, stig
            try:
                job = self.job = StigmationJob(
                    ctx, sample.wd, stig, t, half=p['stigmation_half'],
                    limit=p['stigmator_limit'], tolerance=p['stigmation_tolerance'],
                    max_pairs=p['stigmation_max_pairs'],
                    approach_margin=p['approach_margin'], max_step=p['max_wd_step'])
            except ValueError as exc:
                self.start_stig = None                 # nothing was changed
                self._abort(f'failed: {exc}', state)
                return
            cmd = job.begin(sample)
        else:
            cmd = job.on_sample(sample, t)
        values = self._stigmation_values(job)
        if cmd is not None and job.phase != 'return':
            self._send(cmd)
            self._report('running', state, **values)
            return
        if cmd is not None:                        # failed: back to the start
            self._send(cmd)
        self.gate.clear()
        if job.status == 'converged':
            self.get_logger().info(
                f'stigmation converged in {job.frames} frames ({job.pairs} pairs): '
                f'stigmators [{job.stigmator[0] * 1e6:.3f}, {job.stigmator[1] * 1e6:.3f}] µm, '
                f'working distance {job.result * 1e3:.4f} mm, residual measured '
                f'[{job.estimate[0] * 1e6:.3f}, {job.estimate[1] * 1e6:.3f}] '
                f'± {job.residual_sigma * 1e6:.3f} µm')
            self._finish('converged', state, frames=job.frames, result=job.result, **values)
            return
        self._abort(job.status, state, restore=False, **values)

    def _stigmation_values(self, job: StigmationJob) -> dict:
        return {'pairs': job.pairs, 'stigmator_x': job.stigmator[0],
                'stigmator_y': job.stigmator[1], 'astigmatism_x': job.estimate[0],
                'astigmatism_y': job.estimate[1], 'residual_sigma': job.residual_sigma,
                'gain': job.gain}

    def _make_first_job(self, ctx: FocusContext, sample: Sample, t: float) -> FocusJob:
        method = self.method
        if self.phase == 'execution' and self.init_law is not None:
            start = self.init_law.kappa_step()
            cost = _cost_at(self.init_law, start)
            law = self._make_law('servo', ctx, start_step=start)
            law.alpha *= self.params['execution_gain']
            law.s0 = None if cost is None else sample.s * math.sqrt(cost)
            return self._new_job(law, self.start_wd, t)
        return self._new_job(self._make_law(method, ctx), self.start_wd, t)

    def _restart_execution(self) -> None:
        self.phase = 'execution'
        self.job = None
        self.gate.clear()
        self.mode = 'run'

    def _send(self, cmd: Command) -> None:
        self.gate.sent(self._publish_command(cmd), self._now())

    def _publish_command(self, cmd: Command) -> Command:
        """Publish a focus step or a WD (and the stigmators when it has them); the command
        as sent."""
        if cmd.stigmator is not None:
            self.pub_stig.publish(Float64MultiArray(data=[float(v) for v in cmd.stigmator]))
        for wd in cmd.via:                      # the camera applies them in this order
            self.pub_wd.publish(Float64(data=float(wd)))
        if cmd.step is not None and self.params['use_focus_steps'] and \
                isinstance(self.job, FocusJob) and self.job.law.uses_steps:
            self.pub_step.publish(Int32(data=int(cmd.step)))
            return cmd
        self.pub_wd.publish(Float64(data=float(cmd.wd)))
        return Command(cmd.wd, None, cmd.stigmator, cmd.via)

    def _send_wd(self, wd: float) -> None:
        self._send(Command(float(wd)))

    # -- tracking ------------------------------------------------------------------------

    def _track_frame(self, sample: Sample, state: dict, img: Image,
                     ctx: FocusContext) -> None:
        if self.tracker is None:
            dither = self.params['track_dither'] * ctx.dof
            law = self._make_law('adam', ctx, converge=False, dither=dither)
            if dither > 0:
                law.alpha = self.params['track_alpha'] * ctx.dof
            self.tracker = law
            self.fit_samples = []
            d = self.tracker.start(sample)
        else:
            d = self.tracker.update(sample)
        wd = min(max(d.wd, self.params['wd_min']), self.params['wd_max'])
        step = self.params['max_wd_step']
        wd = min(max(wd, sample.wd - step), sample.wd + step)
        self._send_wd(wd)
        self._publish_depth(self.tracker.estimate, img)
        fit = self._fit_sample(sample, img)
        if fit is not None and self.params['track_fit_pull'] > 0:
            self.tracker.recentre(fit, self.params['track_fit_pull'])
        self._report('tracking', state, level='ok', frame_age=0.0)

    def _fit_frame(self, arr, state: dict, img: Image) -> None:
        """A frame the tracker skips, as a sample of the depth fit only."""
        try:
            s = sharpness(arr, self.params['track_sharpness'], self.roi)
        except RoiError:
            return
        self._fit_sample(Sample(self.wd, s, state.get('focus_step')), img)

    def _fit_sample(self, sample: Sample, img: Image) -> float | None:
        """autofocus/depth_fit: the peak of a parabola through the last track_fit_samples
        samples (``tracking_peak``); returned, None when there is none."""
        n = self.params['track_fit_samples']
        if not n or self.fit_samples is None:
            return None
        self.fit_samples.append(sample)
        del self.fit_samples[:-n]
        fit = tracking_peak(self.fit_samples, n, self.tracker.ctx.dof)
        if fit is not None:
            self._publish_depth(fit, img, self.pub_depth_fit)
        return fit

    # -- topography ----------------------------------------------------------------------

    def _topography_frame(self, arr, state: dict, img: Image, ctx: FocusContext) -> None:
        sweep = self.sweep
        if sweep is None:
            lo, hi = self.params['topography_range']
            if not hi > lo:
                half = self.params['topography_half_range']
                lo, hi = state['working_distance'] - half, state['working_distance'] + half
            lo, hi = max(lo, ctx.wd_min), min(hi, ctx.wd_max)
            step = self.params['topography_step'] or ctx.dof / 3
            win = tuple(int(v) for v in self.params['topography_window'])
            try:
                sweep = self.sweep = TopographySweep(lo, hi, step, win)
            except ValueError as exc:
                self._abort(f'failed: {exc}', state)
                return
            self.start_wd = state['working_distance']
            self.sweep_ctx = ctx
            # Start below the range, so every step of the sweep is approached from below.
            self._send_wd(max(lo - self.params['approach_margin'], ctx.wd_min))
            self._report('running', state, frames=0, total=sweep.total)
            return
        if self.gate.command is None and len(sweep.wds) < sweep.total and \
                self._sweep_due(self.wd, sweep.next_wd()):
            sweep.add(self.wd, arr)
        nxt = sweep.next_wd()
        if nxt is not None:
            self._send_wd(nxt)
            self._report('running', state, frames=len(sweep.wds), total=sweep.total)
            if len(sweep.wds) % 10 == 0 and len(sweep.wds):
                self.get_logger().info(f'topography: {len(sweep.wds)}/{sweep.total} frames')
            return
        result = sweep.result(self.sweep_ctx.dof, state['pixel_size'])
        dmap = result.depth_map(img.width, img.height)
        self.pub_map.publish(image_msg(dmap, '32FC1', img.header.stamp, img.header.frame_id))
        heights = result.step_heights()
        values = {'levels': [lv.depth for lv in result.levels],
                  'step_heights': heights, 'windows': int(result.depth.size)}
        if result.plane is not None:
            values.update(inclination=result.plane.inclination,
                          azimuth=result.plane.azimuth, plane_rmse=result.plane.rmse)
        self.get_logger().info(
            f'topography: {len(result.levels)} levels, step heights '
            f'{", ".join(f"{h * 1e6:.1f}" for h in heights) or "-"} µm, inclination '
            f'{math.degrees(result.plane.inclination) if result.plane else math.nan:.3f}°')
        self._send_wd(self.start_wd)
        self.gate.clear()
        self.sweep = None
        self._finish('converged', state, frames=sweep.total, **values)

    def _sweep_due(self, wd: float, planned: float | None) -> bool:
        """A frame admitted after the sweep's command is at its planned WD (or the
        instrument's rounding of it)."""
        return planned is not None and abs(wd - planned) <= max(self.params['wd_tolerance'],
                                                                1e-9)

    # -- services ------------------------------------------------------------------------

    def _refuse_busy(self) -> None:
        raise Refused(self._busy_reason())

    def _busy_reason(self) -> str:
        return f'a {self.mode} job is running (call autofocus/cancel first)'

    def _begin(self, mode: str, phase: str, method: str | None = None) -> None:
        """A new job: the previous outcome's values are cleared, the limits start now."""
        p = self.params
        self.method = method or p['method']
        self.mode, self.phase, self.job, self.start_wd = mode, phase, None, None
        self.start_stig = None
        self.gate.clear()
        self.limits = None if mode == 'track' else RunLimits(self._now(), p['timeout'],
                                                             p['max_frames'])
        self.jobs += 1
        for key in ('frame_age', 'frames_seen', 'levels', 'step_heights', 'windows',
                    'inclination', 'azimuth', 'plane_rmse', 'total', 'pairs', 'stigmator_x',
                    'stigmator_y', 'astigmatism_x', 'astigmatism_y', 'residual_sigma', 'gain'):
            self.status.values.pop(key, None)
        self.status.publish('tracking' if mode == 'track' else 'running', 'ok',
                            method=self.method, phase=phase, frames=0, result=math.nan,
                            job=self.jobs)

    def _start_run(self, method: str = '') -> str:
        """One autofocus with ``method`` (empty: the parameter); what started, or Refused."""
        if self.mode != 'idle':
            self._refuse_busy()
        if method and method not in LAWS:
            raise Refused(f'method {method!r} is not one of {", ".join(LAWS)}')
        method = method or self.params['method']
        if self.roi is not None and self.frame_size is not None:
            try:
                check_roi(self.roi, *self.frame_size)
            except RoiError as exc:
                raise Refused(str(exc)) from None
        two_phase = method == 'servo' and self.roi is not None
        phase = 'initialization' if (not self.roi or two_phase) else 'single'
        if two_phase and self.init_law is not None:
            phase = 'execution'
        self._begin('run', phase, method)
        return f'{method} started (job {self.jobs})'

    def _start_topography(self) -> str:
        if self.mode != 'idle':
            self._refuse_busy()
        self._begin('topography', 'sweep')
        self.sweep = None
        return f'topography sweep started (job {self.jobs})'

    def _start_stigmate(self) -> str:
        if self.mode != 'idle':
            self._refuse_busy()
        if self.roi is not None and self.frame_size is not None:
            try:
                check_roi(self.roi, *self.frame_size)
            except RoiError as exc:
                raise Refused(str(exc)) from None
        self._begin('stigmate', 'pairs')
        return f'stigmation started (job {self.jobs})'

    def _on_stigmate(self, request, response):
        return serve_trigger(self._start_stigmate, response, self, 'autofocus/stigmate')

    def _on_run(self, request, response):
        return serve_trigger(self._start_run, response, self, 'autofocus/run')

    def _on_track(self, request, response):
        if request.data:
            if self.mode not in ('idle', 'track'):
                response.success = False
                response.message = f'refused: {self._busy_reason()}'
                self.get_logger().error(response.message)
                return response
            self._begin('track', 'tracking')
            self.tracker = None
            response.success, response.message = True, f'tracking focus (job {self.jobs})'
        else:
            if self.mode == 'track':
                self.mode, self.tracker, self.phase = 'idle', None, ''
                self.gate.clear()
                self.status.publish('idle', 'ok')
            response.success, response.message = True, 'tracking off'
        return response

    def _on_cancel(self, request, response):
        if self.mode == 'idle':
            response.success, response.message = True, 'nothing to cancel'
            return response
        what, restored = self.mode, self.start_wd is not None
        self._cancel('cancelled')
        response.success = True
        response.message = f'{what} cancelled' + ('; working distance restored' if restored
                                                  else '')
        return response

    def _on_topography(self, request, response):
        return serve_trigger(self._start_topography, response, self, 'autofocus/topography')

    # -- outputs -------------------------------------------------------------------------

    def _publish_depth(self, wd: float, img: Image, pub=None) -> None:
        msg = Range(radiation_type=Range.ULTRASOUND, field_of_view=0.0,
                    min_range=float(self.params['wd_min']),
                    max_range=float(self.params['wd_max']), range=float(wd))
        msg.header.stamp = img.header.stamp
        msg.header.frame_id = 'sem_pole_piece'
        (pub or self.pub_depth).publish(msg)

    def _report(self, message: str | None, state: dict, level: str | None = None,
                **values) -> None:
        frames = self.job.frames if self.job is not None else values.pop('frames', None)
        if frames is not None:
            values['frames'] = frames
        if self.limits is not None and self.mode != 'idle':
            values['frames_seen'] = self.limits.frames
        self.status.publish(message, level, method=self.method, phase=self.phase,
                            sharpness=self.last_sharpness,
                            working_distance=state.get('working_distance', math.nan),
                            **values)

    def _finish(self, message: str, state: dict, **values) -> None:
        """The job ended: its outcome stays the status' message until the next job."""
        self.mode, self.job, self.tracker, self.sweep, self.limits = 'idle', None, None, \
            None, None
        self.gate.clear()
        level = 'ok' if message in ('converged', 'cancelled') else 'error'
        self._report(message, state, level, **values)
        if message != 'converged':
            self.phase = ''

    def shutdown(self) -> None:
        """SIGINT/SIGTERM: a job that runs is cancelled as by autofocus/cancel (the WD goes
        back to where it started); tracking just stops, the lens where it is."""
        if self.mode in ('run', 'topography', 'stigmate'):
            self._cancel('cancelled: the node was stopped')

    def _cancel(self, message: str) -> None:
        """End the job as ``message``, the WD back at its start."""
        if self.mode in ('run', 'stigmate') and self.job is not None:
            self.job.cancel()
        self._abort(message, self.last_state)

    def _abort(self, message: str, state: dict, restore: bool = True, **values) -> None:
        """Failed, timed out or cancelled: the working distance (and the stigmators) go back
        to where the job started (``restore``), the status says why."""
        frames = self.job.frames if self.job is not None else 0
        if restore and self.start_wd is not None:
            self.pub_wd.publish(Float64(data=float(self.start_wd)))
        if restore and self.start_stig is not None:
            self.pub_stig.publish(Float64MultiArray(data=[float(v) for v in self.start_stig]))
        where = f'; back at {self.start_wd * 1e3:.4f} mm' if self.start_wd is not None else ''
        if message.startswith('failed'):
            self.get_logger().error(f'{self.mode} {message}{where}')
        else:
            self.get_logger().info(f'{self.mode} {message}{where}')
        self.job = None
        if self.mode == 'stigmate':               # the stigmators as the job left them
            values['stigmator_x'], values['stigmator_y'] = self.start_stig or (math.nan,) * 2
        self._finish(message, state, frames=frames, result=math.nan, **values)


def _stigmators(state: dict) -> tuple[float, float] | None:
    """The frame's two stigmator values, None where the state has no finite ones."""
    x, y = state.get('stigmator_x', math.nan), state.get('stigmator_y', math.nan)
    if not (isinstance(x, float) and isinstance(y, float) and math.isfinite(x)
            and math.isfinite(y)):
        return None
    return x, y


def _positive_integers(value) -> str | None:
    if not value or not all(isinstance(v, int) and v > 0 for v in value):
        return 'needs one or more positive integers'
    return None


def _cost_at(law: ServoLaw, step: int | None) -> float | None:
    """The initialization's cost (s₀/s)² at the κ-rule step (kept by the execution phase)."""
    if step is None or law.s0 is None:
        return None
    for x in law.samples:
        if int(round(law.ctx.scale.step(x.wd))) == step and x.s > 0:
            return (law.s0 / x.s) ** 2
    return None


def main() -> int:
    return run_node(AutofocusNode)


if __name__ == '__main__':
    sys.exit(main())
