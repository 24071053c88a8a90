"""Steps shared by the experiments: status values, waiting on a status, calling a service."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from std_srvs.srv import SetBool, Trigger

from sem_experiments import ExperimentFailed
from sem_experiments.run_report import named
from sem_ros.conversions import stamp_ns
from sem_ros.graph import Graph, Inbox, WaitTimeout

__all__ = ['Progress', 'autofocus_finished', 'autofocus_job', 'call', 'job_number', 'number',
           'ramp_joints', 'servo_ready', 'set_params', 'start_recorder', 'stop_recorder',
           'truth_at_wd', 'values', 'wait_state']


def values(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def number(msg: DiagnosticStatus, key: str) -> float:
    try:
        return float(values(msg).get(key, 'nan'))
    except ValueError:
        return math.nan


class Progress:
    """A long job's progress in the terminal, fed its statuses (``wait_state``'s
    ``progress``): a line each time the status value ``done`` passes another ``fraction`` of
    ``total`` (the value of that name, or a number; a ``done`` value of the form ``n/total``
    carries both), and at least every ``every`` s, with the count, the time since the first
    status and the rate. With ``text``, every ``every`` s the line ``text(status)`` instead."""

    def __init__(self, say, what: str, done: str = 'frames', total: str | int = 'total',
                 unit: str = 'frames', fraction: float = 0.1, every: float = 10.0,
                 text=None):
        self.say, self.what, self.done, self.total = say, what, done, total
        self.unit, self.fraction, self.every, self.text = unit, fraction, every, text
        self.t0: float | None = None
        self.t_said = -math.inf
        self.next = 0.0

    def __call__(self, msg: DiagnosticStatus) -> None:
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now
        if self.text is not None:
            if now - self.t_said >= self.every:
                self.t_said = now
                self.say(f'{self.what}: {self.text(msg)} ({now - self.t0:.0f} s)')
            return
        raw = values(msg).get(self.done, '')
        if '/' in raw:                                   # 'n/total'
            a, _, b = raw.partition('/')
            n, total = _float(a), _float(b)
        else:
            n = number(msg, self.done)
            total = float(self.total) if isinstance(self.total, (int, float)) \
                else number(msg, self.total)
        if not (math.isfinite(n) and n > 0):
            return
        if n < self.next and now - self.t_said < self.every:
            return
        step = max(1.0, math.ceil(total * self.fraction)) if math.isfinite(total) else 1.0
        self.next = (math.floor(n / step) + 1) * step
        self.t_said = now
        elapsed = now - self.t0
        rate = f', {n / elapsed:.1f} {self.unit}/s' if elapsed > 0 else ''
        of = f'/{total:.0f}' if math.isfinite(total) else ''
        self.say(f'{self.what}: {n:.0f}{of} {self.unit} ({elapsed:.0f} s{rate})')


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def wait_state(inbox: Inbox, done, timeout: float, what: str, since: int,
               progress=None) -> DiagnosticStatus:
    """The first status from index ``since`` for which done(msg) holds; ``progress(msg)`` on
    every other one."""
    t_end = time.monotonic() + timeout
    i = since
    while True:
        left = t_end - time.monotonic()
        if left <= 0:
            raise ExperimentFailed(f'{what}: not within {timeout:.0f} s')
        try:
            msg = inbox.wait(timeout=min(left, 5.0), since=i, what=what)
        except WaitTimeout:
            continue
        i = inbox.messages.index(msg, i) + 1
        if done(msg):
            return msg
        if progress is not None:
            progress(msg)


def call(graph: Graph, name: str, retry_on: str | tuple[str, ...] = '',
         patience: float = 60.0, srv=Trigger, data: bool | None = None) -> str:
    """Call a Trigger (or, with ``srv=SetBool``, a SetBool with ``data``) service; a refusal
    containing ``retry_on`` (a node not ready yet; or any of several) is retried for
    ``patience`` seconds; any other refusal, or one past it, fails the experiment."""
    waits = [w for w in ((retry_on,) if isinstance(retry_on, str) else retry_on) if w]
    req = SetBool.Request(data=data) if srv is SetBool else None
    t_end = time.monotonic() + patience
    while True:
        res = graph.probe.call(name, srv, req, timeout=30)
        if res.success:
            return res.message
        if not any(w in res.message for w in waits) or time.monotonic() > t_end:
            raise ExperimentFailed(f'{name} refused: {res.message}')
        time.sleep(0.5)


def set_params(graph: Graph, node: str, **values) -> None:
    """Set parameters of ``node`` (its fully qualified name); a refusal fails the
    experiment with the node's reason."""
    for res in graph.probe.set_parameters(node, **values):
        if not res.successful:
            raise ExperimentFailed(f'{node}: {values} refused: {res.reason}')


def autofocus_finished(msg: DiagnosticStatus) -> bool:
    """An autofocus status that ends a run: converged, cancelled or failed."""
    return msg.message in ('converged', 'cancelled') or msg.message.startswith('failed')


def job_number(msg: DiagnosticStatus | None) -> int:
    """The ``job`` value of an autofocus status: how many jobs the node had started."""
    return int(number(msg, 'job')) if msg is not None and math.isfinite(number(msg, 'job')) \
        else 0


def autofocus_job(graph: Graph, af: Inbox, what: str, service: str = '/autofocus/run',
                  timeout: float = 300.0, progress=None) -> DiagnosticStatus:
    """Call ``service`` (``/autofocus/run`` or ``/autofocus/topography``) and return the
    status that ends the job it started: the node keeps a job's outcome as its message until
    the next job, so a status sent before the call was served still shows the previous
    outcome; the outcome wanted is the first one of a later job (the status' ``job``).
    ``af`` is a latched subscription that has its first message."""
    af.wait(timeout=30, what=f'{what}: an autofocus status')
    before = job_number(af.last)
    n0 = len(af)
    call(graph, service)
    return wait_state(af, lambda m: job_number(m) > before and autofocus_finished(m), timeout,
                      what, n0, progress)


def truth_at_wd(state: Inbox, truth: Inbox, wd: float, since: int = 0, frames: int = 3,
                timeout: float = 30.0, tol: float = 1e-9):
    """``/sim/sem_truth`` of a frame scanned once the column stays at ``wd`` [m]: the frame
    of the last of ``frames`` consecutive ``/sem/state`` messages at it (index >= ``since``),
    matched by stamp.

    Not simply the latest truth: messages of one topic arrive in order, but not in order with
    another topic's, and a loaded subscriber can be frames behind on one of them (a CI run
    read the truth of an autofocus run's third frame after its ``converged``).
    """
    t_end = time.monotonic() + timeout
    run, i = 0, since
    while run < frames:
        try:
            state.wait_count(i + 1, timeout=max(t_end - time.monotonic(), 0.0))
        except WaitTimeout:
            raise WaitTimeout(f'{frames} frames in a row at the working distance '
                              f'{wd * 1e3:.6f} mm within {timeout:.1f} s') from None
        m = state.messages[i]
        run = run + 1 if abs(named(m, 'working_distance') - wd) < tol else 0
        i += 1
    stamp = stamp_ns(m.header.stamp)
    return truth.wait(lambda t: stamp_ns(t.header.stamp) == stamp,
                      timeout=max(t_end - time.monotonic(), 0.1),
                      what=f'/sim/sem_truth of the frame at {stamp} ns')


def ramp_joints(graph: Graph, joints: Inbox, q, steps: int = 1, period: float = 0.1,
                tol: float = 0.3e-6, timeout: float = 30.0, duration: float = 0.0,
                resend_after: float = 2.0) -> None:
    """To joints q, then until the stages are there and still: position set-points from the
    current joints in ``steps`` ramps ``period`` s apart (slow enough for the trackers whatever
    the machine's load), or with ``duration`` [s] one timed trajectory from where they are
    (the driver interpolates it: a smooth motion).

    A command can be lost: a trajectory sent right after the probe's publisher was created
    never moved the robot, twice in the stereo PBVS test (a fresh clone's suite, then a CI
    run; most likely the driver's side had not matched the new publisher yet; 160 such
    publishes on this machine, idle and loaded, all arrived). So when the stages have not
    moved ``resend_after`` s after the motion should have started, the final command is sent
    again (twice at most; harmless if the first was only late: it is the same end)."""
    from builtin_interfaces.msg import Duration
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    topic = '/joint_trajectory_controller/joint_trajectory' if duration > 0 else \
        '/position_controller/commands'
    graph.probe.wait_for_subscriber(topic, timeout=30)
    joints.wait_count(1, timeout=30)
    q = np.asarray(q, dtype=float)
    q0 = np.array(joints.last.position)

    def send(qk) -> None:
        if duration > 0:
            end = JointTrajectoryPoint(positions=[float(v) for v in qk],
                                       velocities=[0.0] * len(qk))
            end.time_from_start = Duration(sec=int(duration),
                                           nanosec=int(round(duration % 1 * 1e9)))
            graph.probe.publish(topic, JointTrajectory(joint_names=list(joints.last.name),
                                                       points=[end]))
        else:
            graph.probe.publish(topic, Float64MultiArray(data=[float(v) for v in qk]))

    since = len(joints) - 1
    for k in range(1, steps + 1):
        send(q0 + (q - q0) * k / steps)
        if k < steps:
            time.sleep(period)
    t_end = time.monotonic() + timeout + duration
    resent = 0
    what = f'joints at {q.tolist()}'
    while True:
        check = min(t_end, time.monotonic() + duration + resend_after) if resent < 2 else t_end
        try:
            joints.wait(lambda m: np.all(np.abs(np.array(m.position[:3]) - q[:3]) < tol) and
                        np.all(np.abs(m.velocity[:3]) < 1e-6), since=since,
                        timeout=max(check - time.monotonic(), 0.0), what=what)
            return
        except WaitTimeout as exc:
            if time.monotonic() >= t_end:
                last = np.array(joints.last.position[:3])
                raise ExperimentFailed(f'{exc}; the command was sent {resent + 1} times; '
                                       f'the stages at {last.tolist()}') from None
        since = len(joints) - 1
        # the stages (what the wait is about; the revolute encoders read a few µrad of noise)
        if resent < 2 and np.all(np.abs(np.array(joints.last.position[:3]) - q0[:3]) < tol):
            resent += 1
            print(f'ramp_joints: the joints have not moved toward {q.tolist()}: sending it '
                  f'again ({resent})', flush=True)
            send(q)
        else:
            resent = 2              # moving: only the time limit is left


def servo_ready(truths: list[Inbox], status: Inbox, frames: int = 40) -> None:
    """Each camera's truth has ``frames`` frames and the visual servo has frames and joints."""
    try:
        for tr in truths:
            tr.wait_count(frames, timeout=90)
        status.wait(lambda m: int(values(m).get('frames', 0)) >= 3 and
                    values(m).get('joints') == 'True', timeout=60,
                    what='frames and joints at the servo')
    except WaitTimeout as exc:
        raise ExperimentFailed(f'the graph did not start: {exc}') from None


def start_recorder(graph: Graph, bag: Path, topics: list[str], sim_time: bool = True,
                   name: str = 'recorder', settle: float = 3.0):
    """scripts/record.sh into ``bag`` (stamped in simulated time with ``sim_time``); waits
    ``settle`` s for its subscriptions to match."""
    extra = ['--ros-args', '-p', 'use_sim_time:=true'] if sim_time else []
    rec = graph.start_script('record.sh', str(bag), *topics, *extra, name=name)
    time.sleep(settle)
    return rec


def stop_recorder(rec, what: str = 'the experiment') -> None:
    """SIGINT finalises the bag; a recorder that does not exit 0 fails the experiment."""
    rec.signal(signal.SIGINT)
    if rec.wait(15) != 0:
        raise ExperimentFailed(f'{what}: the recorder did not finish cleanly:\n'
                               f'{rec.log_text()[-2000:]}')
