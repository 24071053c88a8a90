"""autofocus_node: autofocus and depth from focus, closed through the SEM contract only.

Reads ``sem/image`` with its ``sem/state`` (paired by stamp) and commands
``sem/working_distance_cmd`` or ``sem/focus_step_cmd``; never reads ``sim/*``. Services:
``autofocus/run`` (one autofocus with the current ``method``; with ``method: servo`` and an
``roi``, the paper's two phases: a global initialization, then the execution phase in the ROI
from the κ-rule step with the gain ×``execution_gain``, restarted when the ROI changes),
``autofocus/track`` (Adam tracking in the ROI, depth every frame), ``autofocus/cancel`` and
``autofocus/topography`` (depth map, step heights and inclination from one focus sweep).
Publishes ``autofocus/depth`` (Range, the in-focus WD, stamped with its frame), while
tracking ``autofocus/depth_fit`` (the same from a parabola through the last samples: less
noisy, lagging),
``autofocus/depth_map`` (32FC1, metres) and ``autofocus/status`` every frame.
"""

from __future__ import annotations

import math
import sys

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, Range
from std_msgs.msg import Float64, Int32
from std_srvs.srv import SetBool, Trigger

from autofocus_node.depth import TopographySweep
from autofocus_node.job import Command, FocusJob
from autofocus_node.laws import LAWS, AdamLaw, FocusContext, Sample, ServoLaw, tracking_peak
from autofocus_node.sharpness import MEASURES, RoiError, check_roi, sharpness
from sem_core.optics import FocusStepScale, depth_of_field_of_pixel
from sem_ros.conversions import image_msg
from sem_ros.frames import Frame, FrameSync, RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import run_node
from sem_ros.status import StatusPublisher

WD_TOLERANCE = 1e-9        # m: a frame is valid for a command when its WD is this close


class AutofocusNode(Node):
    def __init__(self):
        super().__init__('autofocus_node')
        self.frame_size: tuple[int, int] | None = None     # (w, h) of the last valid frame
        self.params = p = Parameters(self)
        p.declare('method', 'servo', 'focus law of autofocus/run', choices=list(LAWS))
        p.declare('sharpness', 'normalized_variance', 'focus measure of autofocus/run',
                  choices=list(MEASURES))
        p.declare('track_sharpness', 'brenner', 'focus measure of tracking (a high-pass '
                  'measure peaks more sharply near focus)', choices=list(MEASURES))
        p.declare('roi', [0, 0, 0, 0], 'region of interest [x, y, w, h] px (all 0: whole frame)',
                  validate=self._check_roi)
        p.declare('wd_min', 3e-3, 'smallest working distance commanded [m]', lo=0.0, hi=0.1)
        p.declare('wd_max', 50e-3, 'largest working distance commanded [m]', lo=0.0, hi=0.1)
        p.declare('max_wd_step', 2e-3, 'largest working-distance change per frame [m]',
                  lo=1e-7, hi=0.05)
        p.declare('timeout', 120.0, 'time-out of one run [s of ROS time]', lo=0.1, hi=3600.0)
        p.declare('approach_margin', 20e-6, 'final approach from below by at least [m]',
                  lo=0.0, hi=1e-3)
        p.declare('prominence', 0.03, 'relative height of a peak over its sides', lo=0.0,
                  hi=1.0)
        p.declare('servo_alpha', 20.0, 'servo gain α [focus steps]', lo=0.1, hi=5000.0)
        p.declare('servo_threshold', -0.01, 'secondary-task stop threshold', lo=-10.0, hi=0.0)
        p.declare('execution_gain', 5.0, 'gain factor of the execution phase', lo=0.1, hi=100.0)
        p.declare('use_focus_steps', True, 'servo and search command focus steps')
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
        p.declare('search_steps', [100, 20, 1], 'coarse-to-fine step sizes [focus steps]')
        p.declare('search_half_range', 500, 'coarse sweep half range [focus steps]', lo=1,
                  hi=4000)
        p.declare('model_probe', 8.0, 'first probes of the model law [DOF]', lo=0.1, hi=100.0)
        p.declare('model_max_jump', 40.0, 'largest model jump [DOF]', lo=1.0, hi=500.0)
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
        self.pub_depth = self.create_publisher(Range, 'autofocus/depth', 10)
        self.pub_depth_fit = self.create_publisher(Range, 'autofocus/depth_fit', 10)
        self.pub_map = self.create_publisher(Image, 'autofocus/depth_map', 2)
        self.status = StatusPublisher(self, 'autofocus/status')
        self.create_service(Trigger, 'autofocus/run', self._on_run)
        self.create_service(SetBool, 'autofocus/track', self._on_track)
        self.create_service(Trigger, 'autofocus/cancel', self._on_cancel)
        self.create_service(Trigger, 'autofocus/topography', self._on_topography)

        self.wd: float | None = None                 # working distance of the last frame
        self.mode = 'idle'                           # idle, run, track, topography
        self.job: FocusJob | None = None
        self.pending: list[FocusJob] = []            # execution phase after initialization
        self.tracker: AdamLaw | None = None
        self.sweep: TopographySweep | None = None
        self.sweep_start: float | None = None
        self.expected: float | None = None           # WD the next valid frame must have
        self.fit_samples: list[Sample] | None = None   # tracking: the depth fit's samples
        self.phase = ''
        self.init_law: ServoLaw | None = None        # the last initialization phase
        self.last_sharpness = math.nan
        self.frames = 0
        self.status.publish('idle', method=p['method'], phase='', frames=0,
                            sharpness=math.nan, working_distance=math.nan)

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
        if 'roi' in changed and self.mode in ('track', 'run') and self.phase == 'execution':
            self.get_logger().info('ROI changed: the execution phase restarts')
            self._restart_execution()

    @property
    def roi(self) -> list[int] | None:
        roi = list(self.params['roi'])
        return roi if any(roi) else None

    def _ctx(self, state: dict) -> FocusContext:
        dof = depth_of_field_of_pixel(state['pixel_size'], state['working_distance'],
                                      state['aperture'])
        return FocusContext(dof, self.params['wd_min'], self.params['wd_max'], self.scale)

    # -- frames --------------------------------------------------------------------------

    def _frame(self, frame: Frame) -> None:
        img, state, arr = frame.msg, frame.state, frame.image
        self.frame_size = (img.width, img.height)
        self.wd = state['working_distance']
        self.frames += 1
        t = frame.t
        if self.mode == 'idle':            # the focus measure still shown, of every frame
            try:
                self.last_sharpness = sharpness(arr, self.params['sharpness'], self.roi)
            except RoiError:
                self.last_sharpness = math.nan
            self._report('idle', state)
            return
        if self.expected is not None and abs(self.wd - self.expected) > WD_TOLERANCE:
            if self.mode == 'track' and self.tracker is not None \
                    and self.params['track_fit_all_frames']:
                self._fit_frame(arr, state, img)        # a sample at its own WD all the same
            return                                      # the command is not applied yet
        roi = None if (self.mode == 'run' and self.phase == 'initialization') else self.roi
        try:
            if self.mode == 'topography':
                self._topography_frame(arr, state, img)
                return
            measure = self.params['track_sharpness' if self.mode == 'track' else 'sharpness']
            s = sharpness(arr, measure, roi)
        except RoiError as exc:
            self._stop(f'failed: {exc}', state)
            return
        self.last_sharpness = s
        sample = Sample(self.wd, s, state.get('focus_step'))
        if self.mode == 'track':
            self._track_frame(sample, state, img)
        else:
            self._run_frame(sample, state, img, t)

    # -- runs ----------------------------------------------------------------------------

    def _make_law(self, name: str, ctx: FocusContext, **extra):
        p = self.params.values
        if name == 'servo':
            return ServoLaw(ctx, alpha=p['servo_alpha'], threshold=p['servo_threshold'],
                            prominence=p['prominence'], **extra)
        if name == 'adam':
            return AdamLaw(ctx, p['adam_alpha'], p['adam_beta1'], p['adam_beta2'],
                           p['adam_delta'], prominence=p['prominence'], **extra)
        if name == 'search':
            return LAWS['search'](ctx, tuple(int(v) for v in p['search_steps']),
                                  int(p['search_half_range']), p['prominence'])
        return LAWS['model'](ctx, probe=p['model_probe'], max_jump=p['model_max_jump'],
                             prominence=p['prominence'])

    def _new_job(self, law, start_wd: float, t: float) -> FocusJob:
        p = self.params.values
        return FocusJob(law, law.ctx, start_wd, t, p['timeout'], p['max_wd_step'],
                        p['approach_margin'])

    def _run_frame(self, sample: Sample, state: dict, img: Image, t: float) -> None:
        if self.job is None:                       # first valid frame of a new run
            ctx = self._ctx(state)
            self.job = self._make_first_job(ctx, sample, t)
            cmd = self.job.begin(sample)
        else:
            cmd = self.job.on_sample(sample, t)
        if cmd is not None:
            self._send(cmd)
            self._report('running', state)
            return
        job = self.job
        self.expected = None
        if job.status == 'converged':
            if isinstance(job.law, ServoLaw) and self.phase == 'initialization':
                self.init_law = job.law
            self._publish_depth(job.result, img)
            if self.phase == 'initialization' and self.roi and \
                    self.params['method'] == 'servo':
                self.get_logger().info(f'initialization converged at {job.result * 1e3:.4f} '
                                       f'mm in {job.frames} frames; execution phase in the ROI')
                self._restart_execution()
                return
            self.get_logger().info(f'{job.law.name} converged at {job.result * 1e3:.4f} mm '
                                   f'in {job.frames} frames')
        else:
            self.get_logger().warning(f'{job.law.name} {job.status}; back at '
                                      f'{job.start_wd * 1e3:.4f} mm')
        self.job = None
        self._stop(job.status, state, frames=job.frames, result=job.result)

    def _make_first_job(self, ctx: FocusContext, sample: Sample, t: float) -> FocusJob:
        method = self.params['method']
        if self.phase == 'execution' and self.init_law is not None:
            start = self.init_law.kappa_step()
            cost = _cost_at(self.init_law, start)
            law = self._make_law('servo', ctx, start_step=start)
            law.alpha *= self.params['execution_gain']
            law.s0 = None if cost is None else sample.s * math.sqrt(cost)
            return self._new_job(law, sample.wd, t)
        return self._new_job(self._make_law(method, ctx), sample.wd, t)

    def _restart_execution(self) -> None:
        self.phase = 'execution'
        self.job = None
        self.expected = None
        self.mode = 'run'

    def _send(self, cmd: Command) -> None:
        self.expected = cmd.wd
        if cmd.step is not None and self.params['use_focus_steps'] and self.job is not None \
                and self.job.law.uses_steps:
            self.pub_step.publish(Int32(data=int(cmd.step)))
        else:
            self.pub_wd.publish(Float64(data=float(cmd.wd)))

    # -- tracking ------------------------------------------------------------------------

    def _track_frame(self, sample: Sample, state: dict, img: Image) -> None:
        if self.tracker is None:
            ctx = self._ctx(state)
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
        self.expected = wd
        self.pub_wd.publish(Float64(data=wd))
        self._publish_depth(self.tracker.estimate, img)
        fit = self._fit_sample(sample, img)
        if fit is not None and self.params['track_fit_pull'] > 0:
            self.tracker.recentre(fit, self.params['track_fit_pull'])
        self._report('tracking', state)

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

    def _topography_frame(self, arr, state: dict, img: Image) -> None:
        sweep = self.sweep
        if sweep is None:
            ctx = self._ctx(state)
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
                self._stop(f'failed: {exc}', state)
                return
            self.sweep_start = state['working_distance']
            self.sweep_ctx = ctx
            # Start below the range, so every step of the sweep is approached from below.
            self.expected = max(lo - self.params['approach_margin'], ctx.wd_min)
            self.pub_wd.publish(Float64(data=self.expected))
            self._report('running', state, frames=0, total=sweep.total)
            return
        if len(sweep.wds) < sweep.total and self.wd == sweep.next_wd():
            sweep.add(self.wd, arr)
        nxt = sweep.next_wd()
        if nxt is not None:
            self.expected = nxt
            self.pub_wd.publish(Float64(data=nxt))
            self._report('running', state, frames=len(sweep.wds), total=sweep.total)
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
        self.expected = None
        self.pub_wd.publish(Float64(data=self.sweep_start))
        self.sweep = None
        self._stop('converged', state, frames=sweep.total, **values)

    # -- services ------------------------------------------------------------------------

    def _busy(self, response):
        response.success = False
        response.message = f'refused: a {self.mode} job is running (call autofocus/cancel first)'
        self.get_logger().error(response.message)
        return response

    def _on_run(self, request, response):
        if self.mode != 'idle':
            return self._busy(response)
        if self.roi is not None and self.frame_size is not None:
            try:
                check_roi(self.roi, *self.frame_size)
            except RoiError as exc:
                response.success, response.message = False, f'refused: {exc}'
                return response
        self.mode, self.job, self.expected = 'run', None, None
        two_phase = self.params['method'] == 'servo' and self.roi is not None
        self.phase = 'initialization' if (not self.roi or two_phase) else 'single'
        if two_phase and self.init_law is not None:
            self.phase = 'execution'
        response.success, response.message = True, f'{self.params["method"]} started'
        return response

    def _on_track(self, request, response):
        if request.data:
            if self.mode not in ('idle', 'track'):
                return self._busy(response)
            self.mode, self.tracker, self.expected, self.phase = 'track', None, None, 'tracking'
            response.success, response.message = True, 'tracking focus'
        else:
            if self.mode == 'track':
                self.mode, self.tracker, self.expected, self.phase = 'idle', None, None, ''
                self.status.publish('idle')
            response.success, response.message = True, 'tracking off'
        return response

    def _on_cancel(self, request, response):
        if self.mode == 'idle':
            response.success, response.message = True, 'nothing to cancel'
            return response
        if self.mode == 'run' and self.job is not None:
            self._send(self.job.cancel())
        elif self.mode == 'topography' and self.sweep_start is not None:
            self.pub_wd.publish(Float64(data=self.sweep_start))
        self.job = self.tracker = self.sweep = None
        self.mode, self.expected = 'idle', None
        self.status.publish('cancelled', frames=self.frames)
        response.success, response.message = True, 'cancelled; working distance restored'
        return response

    def _on_topography(self, request, response):
        if self.mode != 'idle':
            return self._busy(response)
        self.mode, self.sweep, self.expected, self.phase = 'topography', None, None, 'sweep'
        response.success, response.message = True, 'topography sweep started'
        return response

    # -- outputs -------------------------------------------------------------------------

    def _publish_depth(self, wd: float, img: Image, pub=None) -> None:
        msg = Range(radiation_type=Range.ULTRASOUND, field_of_view=0.0,
                    min_range=float(self.params['wd_min']),
                    max_range=float(self.params['wd_max']), range=float(wd))
        msg.header.stamp = img.header.stamp
        msg.header.frame_id = 'sem_pole_piece'
        (pub or self.pub_depth).publish(msg)

    def _report(self, message: str, state: dict, **values) -> None:
        frames = self.job.frames if self.job is not None else values.pop('frames', 0)
        self.status.publish(message, method=self.params['method'], phase=self.phase,
                            frames=frames, sharpness=self.last_sharpness,
                            working_distance=state['working_distance'], **values)

    def _stop(self, message: str, state: dict, **values) -> None:
        self.mode, self.job, self.tracker, self.expected = 'idle', None, None, None
        self._report(message, state, **values)
        if not message.startswith('converged'):
            self.phase = ''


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
