"""sem_dashboard: the lab page on localhost (``http://127.0.0.1:<port>/``).

Reads every node's latched status (``status_topics``), ``visual_servo/target`` and the
autofocus node's ``roi`` parameter, and while a page is open ``sem/preview`` (or
``sem/image``: parameter ``frames``) with its ``sem/state`` (paired by stamp) and
``visual_servo/object``; never ``sim/*``. Serves the page (``sem_dashboard.server``): the
live image (at most ``max_fps`` frames a second, downscaled to ``max_side``) with the ROI,
the tracked object, the target and a scale bar; every status; the curves of a run
(``sem_dashboard.view``); buttons for the jobs. A command from the page calls the node's own
service (or, for the servo target, publishes ``visual_servo/target``) and its answer — the
service's ``success`` and ``message`` — goes back to the page that sent it; a service that
is not served is refused saying so.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from sem_core.image import scale_bar
from sem_dashboard.server import PageServer
from sem_dashboard.view import Board, encode_frame
from sem_dashboard.viewer import (
    FramePacer,
    FrameSource,
    StatusSender,
    Watched,
    declare_viewer,
    level_of,
    subscribe_statuses,
)
from sem_ros.frames import Frame, FrameSync
from sem_ros.log import RateLimitedLog
from sem_ros.params import Parameters
from sem_ros.runner import StartupError, run_node
from sem_ros.status import StatusPublisher

# the page's commands: (service type, service name, SetBool's argument or None)
SERVICES = {
    'autofocus_run': (Trigger, '/autofocus/run', None),
    'autofocus_cancel': (Trigger, '/autofocus/cancel', None),
    'autofocus_stigmate': (Trigger, '/autofocus/stigmate', None),
    'autofocus_topography': (Trigger, '/autofocus/topography', None),
    'autofocus_track': (SetBool, '/autofocus/track', 'on'),
    'servo_set_reference': (Trigger, '/visual_servo/set_reference', None),
    'servo_enable': (SetBool, '/visual_servo/enable', 'on'),
    'servo_cancel': (Trigger, '/visual_servo/cancel', None),
    'calibration_acquire': (Trigger, '/calibration/acquire', None),
    'calibration_solve': (Trigger, '/calibration/solve', None),
    'calibration_validate': (Trigger, '/calibration/validate', None),
    'calibration_cancel': (Trigger, '/calibration/cancel', None),
    'robot_stop': (Trigger, '/robot/stop', None),
    'robot_enable': (Trigger, '/robot/enable', None),
}
OBJECT_AGE = 1.0           # s (wall): the tracked object is drawn while this fresh
SERVICE_PATIENCE = 3.0     # s (wall) a command waits for its service to be discovered


class DashboardNode(Node):
    def __init__(self):
        super().__init__('sem_dashboard')
        self.params = p = Parameters(self)
        declare_viewer(p, 'the lab page', 8080, 512)
        p.declare('autofocus_node', '/autofocus_node', 'the autofocus node whose roi is drawn '
                  'and whose method a run sets', read_only=True)
        self._warn = RateLimitedLog(self.get_logger().warning)
        self.board = Board()
        self.roi: list[int] | None = None
        self.object: tuple[float, float, float] | None = None     # (u, v, wall time)
        self.target: tuple[float, float] | None = None
        self.frame_size: tuple[int, int] | None = None
        self.frames_sent = 0
        self.unsent: set[tuple[str, str]] = set()    # ('status', topic) or ('curve', name)
        self.commands: deque = deque()               # from the server's thread
        # service calls in flight: (future, handler of its result, wall-time deadline),
        # polled by a timer (a done-callback on a future of the EventsExecutor crashed the
        # process with a segmentation fault)
        self.pending: list = []
        self.waiting: list = []                      # commands whose service is not seen yet
        self.sync = FrameSync(self._frame, self._warn, required=('pixel_size',), binned=True)
        self.source = FrameSource(self, p['frames'], self.sync, self.get_logger().info)
        self.pacer = FramePacer(self, p['max_fps'], self.source, self._send_frame)
        subscribe_statuses(self, p['status_topics'], self._status)
        self.object_sub = Watched(self, PointStamped, 'visual_servo/object', self._object, 10,
                                  on_drop=self._forget_object)   # while a page is open
        self.create_subscription(PointStamped, 'visual_servo/target', self._target, 10)
        self.pub_target = self.create_publisher(PointStamped, 'visual_servo/target', 10)
        self.clients_ = {name: self.create_client(kind, srv)
                         for name, (kind, srv, _) in SERVICES.items()}
        af = p['autofocus_node'].rstrip('/')
        self.get_params = self.create_client(GetParameters, f'{af}/get_parameters')
        self.set_params = self.create_client(SetParameters, f'{af}/set_parameters')
        self.server = PageServer(p['host'], p['port'], self._on_command,
                                 log=self.get_logger().info)
        try:
            self.server.start()
        except OSError as exc:
            raise StartupError(str(exc)) from None
        self.get_logger().info(f'the lab page: {self.server.url}')
        self.status = StatusPublisher(self, 'dashboard/status')
        self._report()
        # on the steady clock: a page's pace is the viewer's, whatever ROS time does
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.05, self._commands, clock=wall)
        self.create_timer(1.0, self._report, clock=wall)
        self.statuses = StatusSender(self, self._send_statuses)
        self.create_timer(1.0, self._poll_roi, clock=wall)

    # -- inputs ----------------------------------------------------------------------------

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _frame(self, frame: Frame) -> None:
        """A frame arrived: sent when the pacer says (``viewer.FramePacer``)."""
        self.board.clock(frame.t)
        h, w = frame.image.shape
        self.frame_size = (w * frame.binning, h * frame.binning)
        self.pacer.arrived(frame)

    def _send_frame(self, frame: Frame) -> None:
        h, w = frame.image.shape
        b = frame.binning                 # the overlays are in the frame's pixels
        w, h = int(frame.state.get('width', w * b)), int(frame.state.get('height', h * b))
        wall = time.monotonic()
        try:
            jpeg, factor = encode_frame(frame.image, self.params['max_side'],
                                        self.params['jpeg_quality'])
            factor /= b
        except ValueError as exc:
            self._warn('encode', f'a frame was not shown: {exc}')
            return
        self.frames_sent += 1
        st = frame.state
        obj = self.object if self.object is not None and wall - self.object[2] < OBJECT_AGE \
            else None
        meta = {
            'stamp': frame.t, 'time': frame.t - self.board.t0 if self.board.t0 else 0.0,
            'width': w, 'height': h, 'factor': factor, 'number': self.frames_sent,
            'pixel_size': st.get('pixel_size'), 'scale_bar': scale_bar(st['pixel_size'], w),
            'state': {k: st.get(k) for k in ('working_distance', 'magnification',
                                             'dwell_time', 'stigmator_x', 'stigmator_y')},
            'roi': self.roi, 'object': None if obj is None else obj[:2],
            'target': self.target or (0.5 * (w - 1), 0.5 * (h - 1)),
        }
        self.server.send_frame(meta, jpeg)
        self.statuses.send()

    def _status(self, topic: str, msg: DiagnosticStatus) -> None:
        values = {kv.key: kv.value for kv in msg.values}
        level = level_of(msg)
        now = self._now()
        self.board.clock(now)          # the plots' origin, when no frame was read before it
        changed = self.board.status(topic, msg.name, level, msg.message, values, now)
        # kept on the board now, sent when the StatusSender says
        self.unsent.add(('status', topic))
        self.unsent.update(('curve', name) for name in changed)
        self.statuses.hold()

    def _send_statuses(self) -> None:
        """Send what changed on the board since the last time, each status and curve once."""
        unsent, self.unsent = self.unsent, set()
        for kind, name in sorted(unsent):
            if kind == 'status':
                self.server.send({'type': 'status', **self.board.statuses[name]},
                                 key=f'status:{name}')
            else:
                self.server.send({'type': 'curve', 'name': name,
                                  **self.board.curves[name].as_dict()}, key=f'curve:{name}')

    def _object(self, msg: PointStamped) -> None:
        if math.isfinite(msg.point.x) and math.isfinite(msg.point.y):
            self.object = (msg.point.x, msg.point.y, time.monotonic())

    def _target(self, msg: PointStamped) -> None:
        if math.isfinite(msg.point.x) and math.isfinite(msg.point.y):
            self.target = (msg.point.x, msg.point.y)

    def _report(self) -> None:
        self.status.publish('serving', url=self.server.url, pages=len(self.server.clients),
                            frames_sent=self.frames_sent)

    def _poll_roi(self) -> None:
        if not self.get_params.service_is_ready():
            return
        if any(h == self._roi_answer for _, h, _ in self.pending):
            return
        self._await(self.get_params.call_async(GetParameters.Request(names=['roi'])),
                    self._roi_answer)

    def _when_ready(self, cli, then, otherwise, patience: float = SERVICE_PATIENCE) -> None:
        """``then()`` once ``cli``'s service is served (discovery takes a moment after a node
        starts), ``otherwise()`` when it is not within ``patience`` s."""
        if cli.service_is_ready():
            then()
            return
        self.waiting.append((cli, then, otherwise, time.monotonic() + patience))

    def _await(self, future, handler, timeout: float = 10.0) -> None:
        self.pending.append((future, handler, time.monotonic() + timeout))

    def _poll(self) -> None:
        now, waiting = time.monotonic(), []
        for cli, then, otherwise, deadline in self.waiting:
            if cli.service_is_ready():
                then()
            elif now > deadline:
                otherwise()
            else:
                waiting.append((cli, then, otherwise, deadline))
        self.waiting = waiting
        keep = []
        for fut, handler, deadline in self.pending:
            if fut.done():
                handler(fut.result())
            elif now > deadline:
                fut.cancel()
                handler(None)
            else:
                keep.append((fut, handler, deadline))
        self.pending = keep

    def _roi_answer(self, res) -> None:
        if res is None or not res.values:
            return
        roi = [int(v) for v in res.values[0].integer_array_value]
        self.roi = roi if len(roi) == 4 and any(roi) else None

    # -- commands from the page ------------------------------------------------------------

    def _on_command(self, client: int, command: dict) -> None:
        """The server's thread: queued for the node's own (``_commands``)."""
        self.commands.append((client, command))

    def _watch(self) -> None:
        """The frames and the tracked object are read while a page is open, not otherwise."""
        open_ = bool(self.server.clients)
        self.source.watch(open_)
        self.object_sub.watch(open_)

    def _forget_object(self) -> None:
        self.object = None

    def _commands(self) -> None:
        self._watch()
        self._poll()
        while self.commands:
            client, command = self.commands.popleft()
            try:
                self._command(client, command)
            except (TypeError, ValueError, KeyError) as exc:
                self._answer(client, command, False, f'refused: {exc}')

    def _answer(self, client: int, command: dict, ok: bool, message: str) -> None:
        name = command.get('cmd')
        if ok:
            self.get_logger().info(f'page command {name}: {message}')
        else:
            self.get_logger().error(f'page command {name}: {message}')
        self.server.reply(client, {'id': command.get('id'), 'cmd': name, 'ok': ok,
                                   'message': message})

    def _command(self, client: int, command: dict) -> None:
        name, args = command['cmd'], command.get('args') or {}
        if not isinstance(args, dict):
            raise ValueError('args must be an object')
        if name == 'servo_target':
            u, v = float(args['u']), float(args['v'])
            w, h = self.frame_size or (math.inf, math.inf)
            if not (math.isfinite(u) and math.isfinite(v) and 0 <= u < w and 0 <= v < h):
                raise ValueError(f'target ({u}, {v}) px is outside the frame')
            msg = PointStamped()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.point.x, msg.point.y = u, v
            self.pub_target.publish(msg)
            self.target = (u, v)
            self._answer(client, command, True, f'target sent: ({u:.1f}, {v:.1f}) px')
            return
        if name not in SERVICES:
            raise ValueError(f'unknown command {name!r}')
        kind, srv, flag = SERVICES[name]
        cli = self.clients_[name]
        req = kind.Request()
        if flag is not None:
            req.data = bool(args.get(flag, True))

        def call():
            self._when_ready(cli, lambda: self._await(
                cli.call_async(req),
                lambda res: self._service_answer(client, command, srv, res)),
                lambda: self._answer(client, command, False, f'refused: {srv} is not served '
                                                             '(is its node running?)'))
        method = args.get('method') if name == 'autofocus_run' else None
        if method:
            self._set_method(str(method), client, command, call)
        else:
            call()

    def _service_answer(self, client: int, command: dict, srv: str, res) -> None:
        if res is None:
            self._answer(client, command, False, f'{srv} gave no answer')
            return
        self._answer(client, command, bool(res.success), res.message or
                     ('done' if res.success else 'refused'))

    def _set_method(self, method: str, client: int, command: dict, then) -> None:
        """``method`` on the autofocus node first (its parameter service says whether it
        takes it), then ``then``."""
        param = Parameter(name='method', value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=method))
        def done(res):
            if res is None or not res.results or not res.results[0].successful:
                reason = res.results[0].reason if res is not None and res.results else ''
                self._answer(client, command, False, f'refused: method {method!r}: {reason}')
                return
            then()
        self._when_ready(self.set_params, lambda: self._await(
            self.set_params.call_async(SetParameters.Request(parameters=[param])), done),
            lambda: self._answer(client, command, False, 'refused: the autofocus node\'s '
                                                         'parameters are not served'))

    def shutdown(self) -> None:
        self.server.stop()


def main() -> int:
    return run_node(DashboardNode)


if __name__ == '__main__':
    sys.exit(main())
