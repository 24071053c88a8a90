"""The visual servo loop, ROS-free: frames and joints in, velocity commands out.

``ServoLoop`` is everything ``visual_servo_node`` does between its messages: the frame timing
and staleness of each camera (``FrameClock``), the joints at each frame's stamp
(``JointBuffer``; a frame ahead of the joint_states waits for them), the trackers and the
reference, the target (and its velocity, for a moving one), the law of the mode behind one
interface (``Measurement`` → ``Command``), the stages' play crossed (``PlayCrossing``), the
velocity scaled into the limits, convergence, and the state (``ServoState``). What it sends,
publishes and logs goes through ``Outputs``; time comes from ``now()`` (ROS time in the node).

Only fresh frames command: a frame older than ``stale_periods`` frame periods, or whose
joint_states never came, sends one zero velocity instead; between frames ``tick`` repeats the
last command (the driver's watchdog) until its frame is stale. A calibration job (the node's)
is carried as ``job``: its walk gets the joints, and losing the object fails it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from sem_core.kinematics import KinematicModel
from visual_servo_node.control import PlayCrossing, clamp
from visual_servo_node.loop import FrameClock, JointBuffer, ServoState
from visual_servo_node.servo import Command, Measurement, ServoLaw, image_to_camera
from visual_servo_node.tracking import HomographyTracker

MAX_PENDING = 4          # frames that may wait for their joint_states at once

__all__ = ['JOB_FRAME_SILENCE', 'Outputs', 'ServoLoop']

JOINT_HISTORY_S = 5.0     # s: long enough for slow frames at a high real-time factor; a frame
# older than the oldest joint_states kept cannot be servoed
JOINT_HOLD_S = 0.5        # s: a frame this far past the last joint_states uses them as they are
# ROS seconds without a frame after which a calibration job (affine grid, stereo) fails
JOB_FRAME_SILENCE = 5.0


class Outputs(Protocol):
    """What the loop sends and says (the node: publishers and its logger)."""

    def send(self, qdot: np.ndarray) -> None: ...                 # joint velocities
    def tracked(self, frame: Any, centre: np.ndarray) -> None: ...  # camera 1's object [px]
    def error(self, frame: Any, error: np.ndarray) -> None: ...   # the law's error [m]
    def warn(self, key: str, text: str) -> None: ...              # rate-limited per key
    def info(self, text: str) -> None: ...
    def warning(self, text: str) -> None: ...
    def failure(self, text: str) -> None: ...


class ServoLoop:
    """``frame`` (duck-typed: ``t`` [s, mid-frame], ``image``, ``state`` with ``pixel_size``)
    of camera ``cam``; ``p``: the node's parameters (a mapping, read when used)."""

    def __init__(self, mode: str, cameras: int, model: KinematicModel, p: Mapping[str, Any],
                 out: Outputs, now: Callable[[], float], limit: Callable[[], np.ndarray],
                 play_crossing: float):
        self.mode, self.model, self.p, self.out, self.now = mode, model, p, out, now
        self.limit = limit                      # the velocity limits [m/s, rad/s] now
        self.joint_buffer = JointBuffer(JOINT_HISTORY_S, JOINT_HOLD_S)
        self.clocks = [FrameClock() for _ in range(cameras)]
        self.last: list[Any] = [None] * cameras                   # last frame per camera
        self.trackers: list[HomographyTracker | None] = [None] * cameras
        self.tracked: list[tuple[float, np.ndarray] | None] = [None] * cameras  # (t, centre)
        self.depth: tuple[float, float] | None = None             # (range, stamp s)
        self.target: np.ndarray | None = None                      # px (and z offset in pbvs)
        self.target_t: float | None = None
        self.target_v = np.zeros(3)
        self.reference: dict | None = None
        self.law: ServoLaw | None = None
        self.enabled = False
        self.state = ServoState.IDLE
        self.failure = ''                                          # why, when FAILED
        self.detail: dict = {}
        self.last_cmd: tuple[np.ndarray, float, int] | None = None   # (qdot, frame t, cam)
        self.pending: list[tuple[Any, float]] = []      # frames waiting for their joint_states
        self.converged_frames = 0
        self.job: Any = None                             # the node's calibration job, if any
        self.frames = 0
        self.play = PlayCrossing(model.play, play_crossing)

    # -- inputs ----------------------------------------------------------------------------

    def joints(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        problem = self.joint_buffer.add(t, q, qd)      # (a much older one: a new sim clock)
        if problem is not None:
            self.out.warn('joints', f'ignoring {problem}')
            return
        self.play.joints(q, t)
        if self.job is not None:
            self.job.walk.joints(q, qd, t)
        while self.pending and t >= self.pending[0][0].t:
            frame, T = self.pending.pop(0)
            self._servo_pending(frame, T)

    def depth_input(self, value: float, t: float) -> None:
        if not math.isfinite(value) or value <= 0:
            self.out.warn('depth', f'ignoring autofocus/depth {value!r}')
            return
        self.depth = (float(value), t)

    def set_target(self, x: float, y: float, z: float, t: float) -> None:
        if not all(math.isfinite(v) for v in (x, y, z)):
            self.out.warn('target', f'refusing target ({x}, {y}, {z}): not finite; keeping '
                                    'the previous one')
            return
        frame = self.last[0]
        if frame is not None:
            h, w = frame.image.shape
            if not (0 <= x <= w - 1 and 0 <= y <= h - 1):
                self.out.warn('target_outside', f'refusing target ({x:.1f}, {y:.1f}) px: '
                                                f'outside the {w}×{h} frame; keeping the '
                                                'previous one')
                return
        t = t or self.now()
        if self.target is not None and self.target_t is not None and t > self.target_t:
            self.target_v = (np.array([x, y, z]) - self.target) / (t - self.target_t)
        else:
            self.target_v = np.zeros(3)
        self.target, self.target_t = np.array([x, y, z]), t

    def next_target(self, tgt: np.ndarray, T: float) -> np.ndarray:
        """f*(k+1): the target one frame period ahead, from its recent velocity (a target
        not updated for 0.5 s is taken as still)."""
        if self.target_t is None or self.now() - self.target_t > 0.5:
            return tgt
        return tgt + self.target_v * T

    def frame(self, cam: int, frame: Any) -> bool:
        """Track the frame (every frame, in order: KLT needs small steps); True when it is
        fresh and the object (if tracked) was found: then it may command or feed a job."""
        now = self.now()
        if not self.clocks[cam].add(frame.t, now):
            self.out.warn('order', 'skipping a frame not newer than the last one')
            return False
        self.last[cam] = frame
        if cam == 0:
            self.frames += 1
        tracker = self.trackers[cam]
        if tracker is not None:
            res = tracker.update(frame.image)
            self.detail['inliers'] = res.inliers
            if cam == 0:
                self.detail['keyframes'] = tracker.redetections
                self.detail['on_reference'] = tracker.on_reference
            if not res.ok:
                self.lose(f'camera {cam + 1}: {res.reason}' if len(self.trackers) > 1
                          else res.reason)
                return False
            self.tracked[cam] = (frame.t, np.array(res.centre))
            if cam == 0:
                self.out.tracked(frame, np.array(res.centre))
        stale = self.clocks[cam].stale(frame.t, now, self.p['stale_periods'])
        if stale is not None:
            age, limit = stale
            self.out.warn('stale', f'a frame {age:.3f} s old (more than {limit:.3f} s after '
                                   'its end): tracked, but no command from stale frames')
            self.zero_once()
            return False
        return True

    def servo(self, cam: int, frame: Any) -> None:
        """A fresh frame, servoing: camera 1's commands the law."""
        T = self.clocks[cam].period
        if cam == 0 and self.enabled and self.law is not None and T is not None and \
                self.tracked[0] is not None and self.reference is not None:
            self._servo(frame, T)

    # -- the law ---------------------------------------------------------------------------

    def _servo(self, frame: Any, T: float) -> None:
        q = self.joint_buffer.at(frame.t)
        if q is None and self.joint_buffer.lags(frame.t):
            # The drive's joint_states lag the frame (a loaded machine, a high real-time
            # factor): the frame waits for them (joints) rather than being dropped, in order
            # with the others waiting; one gone stale meanwhile commands nothing. (A newer
            # frame used to replace the one waiting: with the joints more than a frame
            # period behind, no frame was ever commanded and nothing said why — a fresh
            # clone's calibration test waited 180 s for a servo error.)
            self.pending.append((frame, T))
            if len(self.pending) > MAX_PENDING:
                old = self.pending.pop(0)[0]
                self.out.warn('joints', f'joint_states lag the frames by more than '
                                        f'{MAX_PENDING} frames ({frame.t - old.t:.3f} s): the '
                                        'oldest frame waiting for them is dropped')
            return
        self.pending = [p for p in self.pending if p[0].t > frame.t]
        if q is None:
            self.out.warn('joints', 'no joint_states near the frame time: no command')
            self.zero_once()
            return
        assert self.tracked[0] is not None and self.reference is not None
        centre = self.tracked[0][1]
        tgt = self.target if self.target is not None else self.reference['target']
        try:
            cmd = self._command(frame, centre, tgt, q, T, frame.state['pixel_size'])
        except (np.linalg.LinAlgError, ValueError) as exc:
            self.fail(f'control law: {exc}')
            return
        if cmd is None:
            return
        if not np.all(np.isfinite(cmd.qdot)):
            self.fail('the control law gave a non-finite velocity')
            return
        self.play.wanted(cmd.qdot if cmd.qdot_image is None else cmd.qdot_image)
        self._send_servo(cmd.qdot)
        self.last_cmd = (cmd.qdot, frame.t, 0)
        self.out.error(frame, cmd.error)
        self.detail['error_px'] = cmd.error_px
        self.detail['error_z'] = float(cmd.error[2]) if self.detail.get('depth_input') \
            in (None, 'driven') else math.nan      # not measured: no depth error to show
        if cmd.error_px <= self.p['converge_px']:
            self.converged_frames += 1
        else:
            self.converged_frames = 0
        self.state = ServoState.CONVERGED \
            if self.converged_frames >= self.p['converge_frames'] else ServoState.SERVOING

    def _servo_pending(self, frame: Any, T: float) -> None:
        """The waiting frame, now that joint_states cover its time: commanded unless it went
        stale meanwhile, or servoing stopped or lost the object."""
        if not (self.enabled and self.job is None and self.law is not None and
                self.reference is not None and self.tracked[0] is not None):
            return
        limit = self.clocks[0].max_age(self.p['stale_periods'])
        age = self.clocks[0].age(frame.t, self.now())
        if limit is not None and age > limit:
            self.out.warn('stale', f'a frame {age:.3f} s old when its joint_states came (more '
                                   f'than {limit:.3f} s after its end): no command')
            self.zero_once()
            return
        self._servo(frame, T)

    def _command(self, frame: Any, centre, tgt, q, T, px) -> Command | None:
        """The frame's measurement, with what this mode's law needs besides, through the
        law; None when an input it needs is missing (the reason is logged)."""
        assert self.law is not None and self.reference is not None
        m = Measurement(np.asarray(centre, dtype=float), tgt[:2], q, px, frame.t, T)
        if self.mode == 'center_homography':
            m.depth_error = self._depth_error(frame.t)
            if self.p['feed_forward']:
                m.qdot = self.joint_buffer.velocities_at(frame.t)
        elif self.mode.startswith('ibvs'):
            m.next_target = self.next_target(tgt, T)[:2]
        else:                       # pbvs_stereo: both cameras' tracks of about the same time
            other = self.tracked[1]
            T2 = self.clocks[1].period or T
            if other is None or \
                    abs(other[0] - frame.t) > max(T, T2) * self.p['stale_periods']:
                self.out.warn('stereo', 'no recent frame of camera 2: no command')
                self.zero_once()
                return None
            m.cameras_xy = (self.camera_xy(0, centre), self.camera_xy(1, other[1]))
            m.target_3d = np.array([*self.camera_xy(0, tgt[:2]),
                                    self.reference['z1'] + tgt[2]])
        return self.law.command(m)

    def _depth_error(self, t: float) -> float | None:
        """Centring: the depth from focus against the reference's, None (the depth axis
        held) when not used or when autofocus/depth is missing or stale (said in
        ``depth_input``)."""
        assert self.reference is not None
        ref_depth = self.reference.get('depth')
        self.detail['depth_input'] = 'off'
        if not self.p['use_depth'] or ref_depth is None:
            return None
        if self.depth is not None and abs(self.depth[1] - t) <= self.p['depth_timeout']:
            self.detail['depth_input'] = 'driven'
            return self.depth[0] - ref_depth
        gone = 'missing' if self.depth is None else f'stale ({t - self.depth[1]:.1f} s old)'
        self.detail['depth_input'] = f'lost: autofocus/depth {gone}'
        self.out.warn('depth', f'autofocus/depth is {gone}: the depth axis is held until it '
                               'comes back')
        return None

    def camera_xy(self, cam: int, uv) -> np.ndarray:
        """An image position of camera ``cam`` in its camera frame [m] (its last frame's
        size and pixel size)."""
        f = self.last[cam]
        return image_to_camera(uv, (f.image.shape[1], f.image.shape[0]), f.state['pixel_size'])

    # -- reference, enable, outcomes -------------------------------------------------------

    def set_reference(self) -> str:
        """The object as it is now, in the last frame of every camera; raises ValueError
        (nothing changed) without a fresh frame. Returns what it took."""
        p = self.p
        if any(f is None for f in self.last):
            raise ValueError('no frame yet from ' + ('both cameras' if len(self.last) > 1
                                                     else 'the camera'))
        # The reference is the object as it is now: not a frame from before a gap (a camera
        # stopped or replaced: a new camera's frames can reach this node seconds after they
        # reach other subscribers), which the next frame may not resemble.
        now = self.now()
        for cam, f in enumerate(self.last):
            stale = self.clocks[cam].stale(f.t, now, p['stale_periods'])
            if stale is not None:
                age, limit = stale
                which = f'camera {cam + 1}' if len(self.last) > 1 else 'the camera'
                raise ValueError(f'the last frame from {which} is {age:.3f} s old (stale: more '
                                 f'than {limit:.3f} s); no reference on it')
        trackers = []
        for f in self.last:
            h, w = f.image.shape
            oc = list(p['object_centre'])
            centre = ((w - 1) / 2, (h - 1) / 2) if min(oc) < 0 else (oc[0], oc[1])
            trackers.append(HomographyTracker(f.image, centre, p['feature_radius'],
                                              p['max_features'], p['min_inliers'],
                                              ransac_px=p['ransac_px'],
                                              segment=p['object_segmentation']))
        f0 = self.last[0]
        h, w = f0.image.shape
        ref: dict[str, Any] = {'centre': trackers[0].centre,
                               'target': np.array([(w - 1) / 2, (h - 1) / 2, 0.0])}
        if self.mode == 'center_homography' and p['use_depth']:
            if self.depth is not None and abs(self.depth[1] - f0.t) <= p['depth_timeout']:
                ref['depth'] = self.depth[0]
            else:
                self.out.warning('no recent autofocus/depth at the reference: the depth axis '
                                 'will not be driven')
        self.trackers = list(trackers)
        self.tracked = [(f.t, np.array(t.centre)) for f, t in zip(self.last, trackers,
                                                                   strict=True)]
        if self.mode == 'pbvs_stereo':
            ref['cams'] = [self.camera_xy(i, t.centre) for i, t in enumerate(trackers)]
        self.reference = ref
        self.reference_depth()
        self.converged_frames = 0
        if self.state in (ServoState.LOST, ServoState.FAILED):
            self.state = ServoState.SERVOING if self.enabled else ServoState.IDLE
        return (f'reference at ({ref["centre"][0]:.1f}, {ref["centre"][1]:.1f}) px with '
                f'{[len(t.ref_pts) for t in trackers]} features on the object '
                f'({", ".join(t.segmentation for t in trackers)})')

    def reference_depth(self) -> None:
        """pbvs_stereo: camera 1's depth of the reference, once the calibration is known."""
        ref = self.reference
        if self.mode == 'pbvs_stereo' and ref is not None and self.law is not None:
            ref['z1'] = self.law.calib.depth(*ref['cams'])        # type: ignore[attr-defined]

    def enable(self, law: ServoLaw) -> str:
        self.law = law
        self.reference_depth()
        self.enabled = True
        self.converged_frames = 0
        self.state = ServoState.SERVOING if self.reference is not None else ServoState.IDLE
        return f'{self.mode} enabled' + (
            '' if self.reference is not None else '; waiting for set_reference')

    def disable(self) -> bool:
        """Servoing off (zero sent); an outcome (converged, lost, failed) stays. Returns
        whether it was on."""
        was = self.enabled
        self.enabled = False
        self._send(np.zeros(6))
        self.last_cmd = None
        if self.job is None and self.state is ServoState.SERVOING:
            self.state = ServoState.IDLE
        return was

    def cancel(self) -> None:
        self.job = None
        self.enabled = False
        self._send(np.zeros(6))
        self.last_cmd = None
        self.state = ServoState.CANCELLED

    def lose(self, reason: str) -> None:
        was_moving = self.last_cmd is not None
        if self.enabled or self.job is not None or was_moving:
            self._send(np.zeros(6))       # (disabled, it commands nothing: others may move)
        self.last_cmd = None
        self.trackers = [None] * len(self.trackers)
        self.tracked = [None] * len(self.tracked)
        self.reference = None
        if self.job is not None:
            self.job = None
            self.state, self.failure = ServoState.FAILED, f'calibration: object lost ({reason})'
        else:
            self.state = ServoState.LOST
        self.detail['reason'] = reason
        self.out.warning(f'object lost: {reason}; zero velocity sent'
                         f'{" (was moving)" if was_moving else ""}; waiting for a new '
                         'reference')

    def failed(self, reason: str) -> None:
        """The state FAILED, saying why (nothing sent)."""
        self.state, self.failure = ServoState.FAILED, reason
        self.out.failure(self.state.message(reason))

    def fail(self, reason: str) -> None:
        """Servoing ends on an error: zero sent, disabled, FAILED."""
        self._send(np.zeros(6))
        self.last_cmd = None
        self.enabled = False
        self.failed(reason)

    # -- outputs ---------------------------------------------------------------------------

    def _send(self, qdot: np.ndarray) -> None:
        self.out.send(qdot)
        self.play.sent(self.now(), qdot)

    def _send_servo(self, qdot: np.ndarray) -> None:
        """A servo law's velocity, with the play crossing of the newest joints, scaled into
        the limits (ours and the robot's)."""
        self._send(clamp(self.play.command(qdot, self.now()), self.limit()))

    def zero_once(self) -> None:
        if self.last_cmd is not None:
            self._send(np.zeros(6))
            self.last_cmd = None

    def stop(self) -> bool:
        """At shutdown: one zero when servoing or a job moved the robot; whether it was sent."""
        if self.enabled or self.job is not None or self.last_cmd is not None:
            self._send(np.zeros(6))
            return True
        return False

    def tick(self) -> None:
        """Between frames: the last command again (the driver's watchdog), until its frame is
        stale; then one zero."""
        if self.last_cmd is None:
            return
        qdot, t, cam = self.last_cmd
        limit = self.clocks[cam].max_age(self.p['stale_periods'])
        if limit is None or self.clocks[cam].age(t, self.now()) > limit:
            self.out.warn('stale_cmd', 'no fresh frame: zero velocity sent')
            self._send(np.zeros(6))
            self.last_cmd = None
        else:
            self._send_servo(qdot)

    # -- what it says ----------------------------------------------------------------------

    def frame_ages(self):
        """(camera, age of its newest frame or None, its staleness limit or None) each."""
        now = self.now()
        for cam, clock in enumerate(self.clocks):
            yield cam, clock.silence(now), clock.max_age(self.p['stale_periods'])

    def job_silence(self) -> float | None:
        """The age of the newest frame when a job has gone without frames for
        JOB_FRAME_SILENCE s (or ten staleness limits, when longer): the job cannot end."""
        for _, age, limit in self.frame_ages():
            if age is not None and age > max(JOB_FRAME_SILENCE, 10 * (limit or 0.0)):
                return age
        return None

    def frame_input(self) -> str:
        """'ok', 'waiting' (no frames yet) or 'lost: …' when a camera's newest frame came
        longer ago than its staleness limit (a camera stopped or killed)."""
        for cam, age, limit in self.frame_ages():
            if age is None:
                return 'waiting'
            if limit is not None and age > limit:
                which = f'camera {cam + 1} ' if len(self.clocks) > 1 else ''
                return f'lost: {which}no frame for {age:.1f} s'
        return 'ok'

    def status(self) -> tuple[str, str, dict]:
        """(message, level, values) of the status."""
        d = self.detail
        depth_input = d.get('depth_input', 'off')
        frame_input = self.frame_input()
        level = 'warn' if (self.state is ServoState.LOST or depth_input.startswith('lost')
                           or frame_input.startswith('lost')) else (
            'error' if self.state is ServoState.FAILED else 'ok')
        return self.state.message(self.failure), level, dict(
            mode=self.mode, enabled=self.enabled, depth_input=depth_input,
            frame_input=frame_input, inliers=d.get('inliers', 0),
            keyframes=d.get('keyframes', 0), on_reference=d.get('on_reference', True),
            error_px=d.get('error_px', math.nan), error_z=d.get('error_z', math.nan),
            frames=self.frames, calibration=d.get('calibration', ''),
            reference=self.reference is not None, joints=bool(self.joint_buffer))
