"""``semros``: the ros2 command line's verbs for this graph, on rclpy (the PyPI wheels carry
no ros2cli). Where ROS 2 is installed from binaries, ``ros2`` takes the same arguments.

    semros topic list [-t] | info TOPIC [-v] | echo TOPIC [TYPE] [--once] [-n N]
                 [--field F] [--timeout S] | hz TOPIC [--window N] [-n N] | pub TOPIC TYPE
                 [YAML] [--once | --rate HZ | -t TIMES]
    semros service list [-t] | type SERVICE | call SERVICE TYPE [YAML]
    semros action list [-t] | info ACTION [-t] | type ACTION
                 | send_goal ACTION TYPE [YAML] [-f] [--timeout S]
    semros param list NODE | get NODE NAME | set NODE NAME VALUE | describe NODE NAME
                 | dump NODE
    semros node list | info NODE
    semros bag record DIR [TOPIC…] | play BAG [replay options] | info BAG
    semros run PACKAGE [ros arguments]

Without a daemon, each command waits ``--spin-time`` (1 s) for the graph to be discovered.
Output is YAML as ros2 prints it; exit 1 when what was asked for did not come (a goal that
did not succeed), 2 for a command that cannot be carried out (an unknown type, a service that
refuses its request). Ctrl-C (or SIGTERM) during ``send_goal`` cancels the goal, as Ctrl-C
does with ros2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import statistics
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence

import yaml

from sem_ros.message_yaml import TypeNameError, field, fill, interface, to_data, to_yaml

__all__ = ['main']

HIDDEN = ('/_', '_action/')             # hidden names and action internals, as ros2 hides them


class CliError(Exception):
    """One line for the user; exit 2."""


class Session:
    """One rclpy context and node for the command, spun on demand."""

    def __init__(self, spin_time: float):
        import rclpy
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        # Ctrl-C is a KeyboardInterrupt here, not a shut-down context: send_goal cancels
        rclpy.init(args=['semros'], signal_handler_options=SignalHandlerOptions.NO)
        from rclpy.parameter import Parameter
        self.node = Node(f'semros_{os.getpid()}', start_parameter_services=False,
                         parameter_overrides=[Parameter('start_type_description_service',
                                                        value=False)])
        self.t_joined = time.monotonic()
        self.spin(spin_time)

    def settled(self, names: Callable[[], dict], quiet: float = 0.7, limit: float = 6.0,
                least: float = 3.5):
        """``names()`` once another node is known, ``least`` s have passed since this command
        joined and nothing has changed for ``quiet`` s, at most ``limit`` s more. Without a
        daemon, discovery trickles in: with one idle participant in the domain, a node list
        with --spin-time 1.0 or 1.5 (and then at least 1.5 s in all) missed a node in 3 of 12
        tries, with --spin-time 3 in none of 6 (the participants answer a newcomer late;
        docs/INTERFACES.md), and right after many
        short-lived participants a plain 1-s wait listed only our own topics 1 time in 4."""
        def seen():
            others = {n for n, _ in self.node.get_node_names_and_namespaces()}
            others.discard(self.node.get_name())
            return others, set(names())
        t_end = time.monotonic() + limit
        last, t_last = seen(), time.monotonic()
        while time.monotonic() < t_end and (not last[0] or time.monotonic() - t_last < quiet
                                            or time.monotonic() - self.t_joined < least):
            self.spin(0.1)
            now = seen()
            if now != last:
                last, t_last = now, time.monotonic()
        return names()

    def spin(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.05, max(t_end - time.monotonic(),
                                                                     0.0)))

    def sleep_until(self, t: float) -> None:
        """Spin until monotonic time ``t``."""
        self.spin(max(t - time.monotonic(), 0.0))

    def spin_until(self, done: Callable[[], bool], timeout: float | None) -> bool:
        t_end = None if timeout is None else time.monotonic() + timeout
        while not done():
            if t_end is not None and time.monotonic() > t_end:
                return False
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        return True

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    # -- the graph -------------------------------------------------------------------------

    def topics(self) -> dict[str, list[str]]:
        return {n: t for n, t in self.node.get_topic_names_and_types()
                if not any(h in n for h in HIDDEN)}

    def services(self) -> dict[str, list[str]]:
        own = f'/{self.node.get_name()}/'
        return {n: t for n, t in self.node.get_service_names_and_types()
                if not any(h in n for h in HIDDEN) and not n.startswith(own)}

    def topic_type(self, topic: str, given: str | None, timeout: float) -> str:
        if given:
            return given
        found = self.spin_until(lambda: topic in self.topics(), timeout)
        if not found:
            raise CliError(f'topic {topic} is not published (give its type to wait for it)')
        types = self.topics()[topic]
        if len(types) != 1:
            raise CliError(f'topic {topic} has {len(types)} types ({", ".join(types)}): '
                           'give one')
        return types[0]

    def qos_for(self, topic: str):
        """ros2's choice: the publishers' reliability and durability where they all agree
        (a latched status comes at once), else reliable, volatile; depth 10."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        infos = self.node.get_publishers_info_by_topic(topic)
        qos = QoSProfile(depth=10)
        if infos:
            if all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                   for i in infos):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
            if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
        return qos


def _node_name(name: str) -> str:
    return name if name.startswith('/') else '/' + name


# -- topic -----------------------------------------------------------------------------------

def _print_list(s: Session, names: Callable[[], dict], show_types: bool) -> int:
    """``topic list`` and ``service list``: the names once discovery settled."""
    for name, types in sorted(s.settled(names).items()):
        print(f'{name} [{", ".join(types)}]' if show_types else name)
    return 0


def _known(s: Session, names: Callable[[], dict], name: str, what: str, timeout) -> dict:
    """``names()`` once ``name`` is among them; CliError after ``timeout``."""
    s.spin_until(lambda: name in names(), timeout)
    known = names()
    if name not in known:
        raise CliError(f'unknown {what} {name}')
    return known


def topic_list(s: Session, a) -> int:
    return _print_list(s, s.topics, a.show_types)


def topic_info(s: Session, a) -> int:
    topics = _known(s, s.topics, a.topic, 'topic', a.timeout)
    pubs = s.node.get_publishers_info_by_topic(a.topic)
    subs = s.node.get_subscriptions_info_by_topic(a.topic)
    print(f'Type: {", ".join(topics[a.topic])}\n')
    for label, infos in (('Publisher', pubs), ('Subscription', subs)):
        print(f'{label} count: {len(infos)}')
        if a.verbose:
            for i in infos:
                q = i.qos_profile
                print(f'  Node name: {i.node_name}\n  Node namespace: {i.node_namespace}\n'
                      f'  Reliability: {q.reliability.name}\n  Durability: '
                      f'{q.durability.name}\n  Depth: {q.depth}')
        print()
    return 0


def topic_echo(s: Session, a) -> int:
    cls = interface(s.topic_type(a.topic, a.type, a.timeout))
    count = 1 if a.once else a.n
    got: list = []

    def on(msg):
        data = to_data(msg)
        if a.field:
            try:
                data = field(data, a.field)
            except KeyError as exc:
                raise CliError(str(exc.args[0])) from None
        text = to_yaml(data) if isinstance(data, (dict, list)) else f'{data}\n'
        sys.stdout.write(text + '---\n')
        sys.stdout.flush()
        got.append(1)
    s.node.create_subscription(cls, a.topic, on, s.qos_for(a.topic))
    done = s.spin_until(lambda: count is not None and len(got) >= count, a.timeout)
    if not done and a.timeout is not None and not got:
        print(f'semros: no message on {a.topic} within {a.timeout:g} s', file=sys.stderr)
        return 1
    return 0


def topic_hz(s: Session, a) -> int:
    cls = interface(s.topic_type(a.topic, a.type, a.timeout or 10.0))
    stamps: deque[float] = deque(maxlen=a.window + 1)
    s.node.create_subscription(cls, a.topic, lambda _m: stamps.append(time.monotonic()),
                               s.qos_for(a.topic), raw=True)
    reports, t_next = 0, time.monotonic() + 1.0
    while a.n is None or reports < a.n:
        s.sleep_until(t_next)
        t_next += 1.0
        if len(stamps) < 2:
            print('no new messages')
            continue
        gaps = [b - a_ for a_, b in zip(list(stamps)[:-1], list(stamps)[1:], strict=True)]
        mean = statistics.fmean(gaps)
        print(f'average rate: {1.0 / mean:.3f}\n\tmin: {min(gaps):.3f}s max: {max(gaps):.3f}s '
              f'std dev: {statistics.pstdev(gaps):.5f}s window: {len(gaps)}')
        sys.stdout.flush()
        reports += 1
    return 0


def _values(text: str | None) -> dict:
    if not text:
        return {}
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CliError(f'the values are not YAML: {exc}'.splitlines()[0]) from None
    if data is not None and not isinstance(data, dict):
        raise CliError(f'the values must be a YAML mapping of fields, not {text!r}')
    return data or {}


def topic_pub(s: Session, a) -> int:
    cls = interface(a.type)
    try:
        msg = fill(cls(), _values(a.values))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    from rclpy.qos import DurabilityPolicy, QoSProfile
    qos = QoSProfile(depth=10)
    if a.transient_local:
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    pub = s.node.create_publisher(cls, a.topic, qos)
    times = 1 if a.once else a.times
    # a message sent before any subscriber matched is lost: wait for one (as ros2 pub -w)
    s.spin_until(lambda: pub.get_subscription_count() > 0, a.wait_matching)
    sent = 0
    period = 1.0 / a.rate
    t_next = time.monotonic()
    while times is None or sent < times:
        pub.publish(msg)
        sent += 1
        print(f'publishing #{sent}: {to_data(msg)}')
        sys.stdout.flush()
        t_next += period
        s.sleep_until(t_next)
    s.spin(0.2)                         # let the last one go out
    return 0


# -- service ---------------------------------------------------------------------------------

def service_list(s: Session, a) -> int:
    return _print_list(s, s.services, a.show_types)


def service_type(s: Session, a) -> int:
    services = _known(s, s.services, a.service, 'service', a.timeout)
    print('\n'.join(services[a.service]))
    return 0


def _filled(msg, text: str | None):
    """``msg`` filled from the command line's YAML; CliError naming what does not fit."""
    try:
        return fill(msg, _values(text))
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _ready(s: Session, ready: Callable[[], bool], what: str, timeout: float) -> bool:
    """Spin until ``ready()``; False (said on stderr) after ``timeout``."""
    if s.spin_until(ready, timeout):
        return True
    print(f'semros: {what} is not available within {timeout:g} s', file=sys.stderr)
    return False


def service_call(s: Session, a) -> int:
    srv = interface(a.type, 'srv')
    request = _filled(srv.Request(), a.values)
    client = s.node.create_client(srv, a.service)
    if not _ready(s, client.service_is_ready, f'service {a.service}', a.timeout):
        return 1
    print(f'requester: making request: {to_data(request)}\n')
    future = client.call_async(request)
    if not s.spin_until(future.done, a.timeout):
        print(f'semros: no response from {a.service} within {a.timeout:g} s', file=sys.stderr)
        return 1
    print('response:')
    sys.stdout.write(to_yaml(to_data(future.result())))
    return 0


# -- action ----------------------------------------------------------------------------------

def _actions(s: Session) -> dict[str, list[str]]:
    from rclpy.action import get_action_names_and_types
    return dict(get_action_names_and_types(s.node))


def _by_node(s: Session, action: str, servers: bool) -> list[str]:
    from rclpy.action.graph import (
        get_action_client_names_and_types_by_node,
        get_action_server_names_and_types_by_node,
    )
    get = get_action_server_names_and_types_by_node if servers else \
        get_action_client_names_and_types_by_node
    found = []
    for name, ns in s.node.get_node_names_and_namespaces():
        try:
            names = get(s.node, name, ns)
        except Exception:             # a node that left meanwhile
            continue
        for n, types in names:
            if n == action:
                found.append((f'{ns.rstrip("/")}/{name}', types))
    return sorted(found)


def action_list(s: Session, a) -> int:
    return _print_list(s, lambda: _actions(s), a.show_types)


def action_type(s: Session, a) -> int:
    actions = _known(s, lambda: _actions(s), a.action, 'action', a.timeout)
    print('\n'.join(actions[a.action]))
    return 0


def action_info(s: Session, a) -> int:
    _known(s, lambda: _actions(s), a.action, 'action', a.timeout)
    # the name comes from the endpoints; the nodes behind them are discovered on their own
    s.spin_until(lambda: _by_node(s, a.action, True) or _by_node(s, a.action, False),
                 a.timeout)
    s.spin(0.5)                      # the other side's endpoints too
    print(f'Action: {a.action}')
    for title, servers in (('Action clients', False), ('Action servers', True)):
        nodes = _by_node(s, a.action, servers)
        print(f'{title}: {len(nodes)}')
        for node, types in nodes:
            print(f'    {node}' + (f' [{", ".join(types)}]' if a.show_types else ''))
    return 0


def action_send_goal(s: Session, a) -> int:
    from rclpy.action import ActionClient

    from sem_ros.actions import GOAL_STATUS
    act = interface(a.type, 'action')
    goal = _filled(act.Goal(), a.values)
    client = ActionClient(s.node, act, a.action)
    print('Waiting for an action server to become available...')
    if not _ready(s, client.server_is_ready, f'action {a.action}', a.timeout):
        return 1
    print('Sending goal:')
    sys.stdout.write(_indent(to_yaml(to_data(goal))))

    def feedback(msg):
        print('Feedback:')
        sys.stdout.write(_indent(to_yaml(to_data(msg.feedback))))

    # Ctrl-C and SIGTERM (`timeout 60 semros action send_goal …`) cancel the goal. They are
    # noted, not raised: a KeyboardInterrupt raised inside rclpy's wait could leave the
    # executor unusable for the cancel (a suite run's send_goal ended after Ctrl-C without
    # "Canceling goal..." or a result). A second Ctrl-C while cancelling quits at once.
    interrupted: list[int] = []

    def stop(signum, frame):
        interrupted.append(signum)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    sent = client.send_goal_async(goal, feedback_callback=feedback if a.feedback else None)
    if not s.spin_until(sent.done, a.timeout):
        print(f'semros: {a.action} did not answer the goal within {a.timeout:g} s',
              file=sys.stderr)
        return 1
    handle = sent.result()
    if not handle.accepted:
        print('Goal was rejected.')
        return 1
    print(f'\nGoal accepted with ID: {bytes(handle.goal_id.uuid).hex()}\n')
    result = handle.get_result_async()
    s.spin_until(lambda: result.done() or bool(interrupted), None)
    if not result.done():
        print('Canceling goal...')
        cancel = handle.cancel_goal_async()
        s.spin_until(cancel.done, 10.0)
        if cancel.done() and cancel.result().goals_canceling:
            print('Goal canceled.')
        else:
            print('Failed to cancel goal')
        s.spin_until(result.done, 10.0)
        if not result.done():
            return 1
    res = result.result()
    print('Result:')
    sys.stdout.write(_indent(to_yaml(to_data(res.result))))
    status = GOAL_STATUS.get(res.status, str(res.status))
    print(f'\nGoal finished with status: {status}')
    return 0 if status == 'SUCCEEDED' else 1


def _indent(text: str) -> str:
    return ''.join(f'    {line}\n' for line in text.splitlines())


# -- param -----------------------------------------------------------------------------------

def _param_call(s: Session, node: str, srv_name: str, request, timeout: float = 5.0):
    from rcl_interfaces import srv
    cls = getattr(srv, srv_name)
    client = s.node.create_client(cls, f'{_node_name(node)}/{_snake(srv_name)}')
    if not s.spin_until(client.service_is_ready, timeout):
        raise CliError(f'node {_node_name(node)} not found (no parameter services)')
    future = client.call_async(fill(cls.Request(), request))
    if not s.spin_until(future.done, timeout):
        raise CliError(f'no answer from {_node_name(node)}')
    return future.result()


def _snake(name: str) -> str:
    return ''.join('_' + c.lower() if c.isupper() else c for c in name).lstrip('_')


def _value(v):
    from rcl_interfaces.msg import ParameterType as T
    return {T.PARAMETER_BOOL: v.bool_value, T.PARAMETER_INTEGER: v.integer_value,
            T.PARAMETER_DOUBLE: v.double_value, T.PARAMETER_STRING: v.string_value,
            T.PARAMETER_BYTE_ARRAY: list(v.byte_array_value),
            T.PARAMETER_BOOL_ARRAY: list(v.bool_array_value),
            T.PARAMETER_INTEGER_ARRAY: list(v.integer_array_value),
            T.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            T.PARAMETER_STRING_ARRAY: list(v.string_array_value)}.get(v.type)


def param_list(s: Session, a) -> int:
    res = _param_call(s, a.node, 'ListParameters', {})
    for name in sorted(res.result.names):
        print(f'  {name}')
    return 0


def param_get(s: Session, a) -> int:
    res = _param_call(s, a.node, 'GetParameters', {'names': [a.name]})
    if not res.values or res.values[0].type == 0:
        raise CliError(f'parameter {a.name} is not set on {_node_name(a.node)}')
    print(f'{_type_word(res.values[0].type)} value is: {_value(res.values[0])}')
    return 0


def _type_word(t: int) -> str:
    return ['Not set', 'Boolean', 'Integer', 'Double', 'String', 'Byte array', 'Boolean array',
            'Integer array', 'Double array', 'String array'][t]


def param_set(s: Session, a) -> int:
    from rclpy.parameter import Parameter
    value = yaml.safe_load(a.value)
    if isinstance(value, str):
        with contextlib.suppress(ValueError):
            value = float(value)             # 5e-2: a number to ros2, a string to YAML 1.1
    try:
        msg = Parameter(a.name, value=value).to_parameter_msg()
    except (TypeError, ValueError) as exc:
        raise CliError(f'{a.value!r} is not a parameter value ({exc})') from None
    from rcl_interfaces.srv import SetParameters
    req = SetParameters.Request(parameters=[msg])
    res = _param_call(s, a.node, 'SetParameters', to_data(req))
    r = res.results[0]
    if r.successful:
        print('Set parameter successful')
        return 0
    print(f'Setting parameter failed: {r.reason}')
    return 2


def param_describe(s: Session, a) -> int:
    res = _param_call(s, a.node, 'DescribeParameters', {'names': [a.name]})
    if not res.descriptors:
        raise CliError(f'parameter {a.name} is not declared on {_node_name(a.node)}')
    d = res.descriptors[0]
    print(f'Parameter name: {d.name}\n  Type: {_type_word(d.type)}\n  Description: '
          f'{d.description}\n  Constraints:')
    if d.read_only:
        print('    Read only: true')
    for r in list(d.floating_point_range) + list(d.integer_range):
        print(f'    Min value: {r.from_value}\n    Max value: {r.to_value}')
    if d.additional_constraints:
        print(f'    {d.additional_constraints}')
    return 0


def param_dump(s: Session, a) -> int:
    names = sorted(_param_call(s, a.node, 'ListParameters', {}).result.names)
    values = _param_call(s, a.node, 'GetParameters', {'names': names}).values
    params = {n: _value(v) for n, v in zip(names, values, strict=True)}
    sys.stdout.write(to_yaml({_node_name(a.node): {'ros__parameters': params}}))
    return 0


# -- node ------------------------------------------------------------------------------------

def node_list(s: Session, a) -> int:
    def nodes() -> dict[str, None]:
        return {f'{ns.rstrip("/")}/{n}': None for n, ns in
                s.node.get_node_names_and_namespaces() if n != s.node.get_name()}
    names = sorted(s.settled(nodes))
    print('\n'.join(names))
    return 0


def node_info(s: Session, a) -> int:
    full = _node_name(a.node)
    ns, _, name = full.rpartition('/')

    def known() -> set[str]:
        return {f'{n_ns.rstrip("/")}/{n}' for n, n_ns in
                s.node.get_node_names_and_namespaces()}
    s.spin_until(lambda: full in known(), a.timeout)
    if full not in known():
        raise CliError(f'unknown node {full}')
    ns = ns or '/'
    print(full)
    sections = (('Subscribers', s.node.get_subscriber_names_and_types_by_node),
                ('Publishers', s.node.get_publisher_names_and_types_by_node),
                ('Service Servers', s.node.get_service_names_and_types_by_node))
    for title, get in sections:
        print(f'  {title}:')
        for topic, types in sorted(get(name, ns)):
            print(f'    {topic}: {", ".join(types)}')
    return 0


# -- bag and run: the project's own tools ----------------------------------------------------

def _exec_module(module: str, argv: Sequence[str]) -> int:
    os.execv(sys.executable, [sys.executable, '-m', module, *argv])


def bag(a, rest: list[str]) -> int:
    if a.verb == 'record':
        return _exec_module('sem_ros.recorder', rest)
    if a.verb == 'play':
        return _exec_module('sem_ros.player', rest)
    return _exec_module('sem_core.bag_tool', [a.verb, *rest])


def run(a, rest: list[str]) -> int:
    """ros2 run's syntax: PACKAGE [EXECUTABLE] [--ros-args …]; our executables carry their
    package's name or a name of their own, so one name is enough."""
    from sem_ros.launch import LaunchError, find_executable, node_argv
    names = [a.package]
    if rest and not rest[0].startswith('-'):
        names.append(rest.pop(0))
    try:
        if len(names) == 2 and find_executable(names[1])[1] != names[0]:
            raise LaunchError(f'package {names[0]!r} has no executable {names[1]!r}')
        argv = node_argv(names[-1], rest)
    except LaunchError as exc:
        print(f'semros run: {exc}', file=sys.stderr)
        return 2
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.pop('SEM_PARAMS_FILE', None)          # this node's, not its children's
    os.execv(argv[0], argv)


# -- the parser ------------------------------------------------------------------------------

def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='semros', description=__doc__.splitlines()[0])
    p.add_argument('--spin-time', type=float, default=1.0,
                   help='seconds to discover the graph first (default 1)')
    sub = p.add_subparsers(dest='command', required=True)

    topic = sub.add_parser('topic').add_subparsers(dest='verb', required=True)
    t = topic.add_parser('list')
    t.add_argument('-t', '--show-types', action='store_true')
    t.set_defaults(fn=topic_list)
    t = topic.add_parser('info')
    t.add_argument('topic')
    t.add_argument('-v', '--verbose', action='store_true')
    t.add_argument('--timeout', type=float, default=5.0, help='wait for it this long')
    t.set_defaults(fn=topic_info)
    t = topic.add_parser('echo')
    t.add_argument('topic')
    t.add_argument('type', nargs='?')
    t.add_argument('--once', action='store_true')
    t.add_argument('-n', type=int, default=None, help='stop after N messages')
    t.add_argument('--field', help='print only this field (a.b.c)')
    t.add_argument('--timeout', type=float, default=None, help='give up after S seconds')
    t.set_defaults(fn=topic_echo)
    t = topic.add_parser('hz')
    t.add_argument('topic')
    t.add_argument('type', nargs='?')
    t.add_argument('--window', '-w', type=int, default=10_000)
    t.add_argument('-n', type=int, default=None, help='stop after N reports (one a second)')
    t.add_argument('--timeout', type=float, default=None)
    t.set_defaults(fn=topic_hz)
    t = topic.add_parser('pub')
    t.add_argument('topic')
    t.add_argument('type')
    t.add_argument('values', nargs='?', default='')
    t.add_argument('-r', '--rate', type=float, default=1.0)
    t.add_argument('-1', '--once', action='store_true')
    t.add_argument('-t', '--times', type=int, default=None)
    t.add_argument('-w', '--wait-matching', type=float, default=5.0,
                   help='seconds to wait for a subscriber first (default 5)')
    t.add_argument('--transient-local', action='store_true')
    t.set_defaults(fn=topic_pub)

    service = sub.add_parser('service').add_subparsers(dest='verb', required=True)
    t = service.add_parser('list')
    t.add_argument('-t', '--show-types', action='store_true')
    t.set_defaults(fn=service_list)
    t = service.add_parser('type')
    t.add_argument('service')
    t.add_argument('--timeout', type=float, default=5.0, help='wait for it this long')
    t.set_defaults(fn=service_type)
    t = service.add_parser('call')
    t.add_argument('service')
    t.add_argument('type')
    t.add_argument('values', nargs='?', default='')
    t.add_argument('--timeout', type=float, default=30.0)
    t.set_defaults(fn=service_call)

    action = sub.add_parser('action').add_subparsers(dest='verb', required=True)
    t = action.add_parser('list')
    t.add_argument('-t', '--show-types', action='store_true')
    t.set_defaults(fn=action_list)
    t = action.add_parser('info')
    t.add_argument('action')
    t.add_argument('-t', '--show-types', action='store_true')
    t.add_argument('--timeout', type=float, default=5.0, help='wait for it this long')
    t.set_defaults(fn=action_info)
    t = action.add_parser('type')
    t.add_argument('action')
    t.add_argument('--timeout', type=float, default=5.0, help='wait for it this long')
    t.set_defaults(fn=action_type)
    t = action.add_parser('send_goal')
    t.add_argument('action')
    t.add_argument('type')
    t.add_argument('values', nargs='?', default='')
    t.add_argument('-f', '--feedback', action='store_true', help='print the feedback')
    t.add_argument('--timeout', type=float, default=30.0,
                   help='wait this long for the server and its answer to the goal')
    t.set_defaults(fn=action_send_goal)

    param = sub.add_parser('param').add_subparsers(dest='verb', required=True)
    for verb, fn, extra in (('list', param_list, ()), ('get', param_get, ('name',)),
                            ('set', param_set, ('name', 'value')),
                            ('describe', param_describe, ('name',)),
                            ('dump', param_dump, ())):
        t = param.add_parser(verb)
        t.add_argument('node')
        for e in extra:
            t.add_argument(e)
        t.set_defaults(fn=fn)

    node = sub.add_parser('node').add_subparsers(dest='verb', required=True)
    node.add_parser('list').set_defaults(fn=node_list)
    t = node.add_parser('info')
    t.add_argument('node')
    t.add_argument('--timeout', type=float, default=5.0, help='wait for it this long')
    t.set_defaults(fn=node_info)

    b = sub.add_parser('bag', help='record | play | info | check | recover (the project\'s '
                       'recorder, player and bag tool; their own options follow)')
    b.add_argument('verb', choices=['record', 'play', 'info', 'check', 'recover'])
    r = sub.add_parser('run', help='start a node with its package\'s parameter file '
                       '(PACKAGE [EXECUTABLE] [--ros-args ...])')
    r.add_argument('package')
    return p


def main(argv: Sequence[str] | None = None) -> int:
    if hasattr(sys.stdout, 'reconfigure'):
        sys.stdout.reconfigure(line_buffering=True)   # feedback as it comes, in a pipe too
    args, rest = parser().parse_known_args(argv)
    if args.command == 'bag':
        return bag(args, rest)
    if args.command == 'run':
        return run(args, rest)
    if rest:
        parser().error(f'unrecognized arguments: {" ".join(rest)}')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    session = None
    try:
        session = Session(args.spin_time)
        return args.fn(session, args)
    except (CliError, TypeNameError) as exc:
        print(f'semros: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    finally:
        if session is not None:
            session.close()


if __name__ == '__main__':
    sys.exit(main())
