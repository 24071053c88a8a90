"""``semros``, the ros2-style command line, verb by verb on a live graph: the robot driver
started by ``semros run``, then every topic, service, param, node and bag verb against it."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
SEMROS = str(ROOT / '.venv' / 'bin' / 'semros')


def semros(graph, *args: str, code: int = 0, timeout: float = 60.0) -> str:
    """One command; a short --spin-time unless given (each verb waits for what it needs:
    the topic, service or node it names, or for the lists, discovery to settle)."""
    spin = () if '--spin-time' in args else ('--spin-time', '0.2')
    proc = subprocess.run([SEMROS, *spin, *args], env=graph.env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == code, (args, proc.returncode, proc.stdout, proc.stderr)
    return proc.stdout + proc.stderr


def documents(text: str) -> list:
    return [yaml.safe_load(d) for d in text.split('---\n') if d.strip()]


def test_every_verb_on_a_live_robot(graph, tmp_path):
    driver = graph.processes.start('driver', [SEMROS, 'run', 'robot_driver_node'])
    status = semros(graph, 'topic', 'echo', '/robot/status', '--once', '--timeout', '30')
    first = documents(status)[0]
    assert first['name'] == '/robot_driver_node' and first['message'] in ('idle', 'starting')
    assert driver.running()

    listed = semros(graph, 'topic', 'list', '-t')
    assert '/joint_states [sensor_msgs/msg/JointState]' in listed.splitlines()
    info = semros(graph, 'topic', 'info', '/joint_states')
    assert 'Type: sensor_msgs/msg/JointState' in info and 'Publisher count: 1' in info
    pos = documents(semros(graph, 'topic', 'echo', '/joint_states', '--once', '--field',
                           'position'))[0]
    assert len(pos) == 6
    two = documents(semros(graph, 'topic', 'echo', '/joint_states', 'sensor_msgs/msg/JointState',
                           '-n', '2'))
    assert len(two) == 2 and two[0]['name'] == ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']
    hz = semros(graph, 'topic', 'hz', '/joint_states', '-n', '2')
    rates = [float(line.split(':')[1]) for line in hz.splitlines()
             if line.startswith('average rate')]
    assert len(rates) == 2 and 150 < rates[-1] < 250, hz            # 200 Hz published

    semros(graph, 'topic', 'pub', '/position_controller/commands',
           'std_msgs/msg/Float64MultiArray', '{data: [2e-5, 0, 0, 0, 0, 0]}', '--once')
    t_end = time.monotonic() + 20
    while True:
        q = documents(semros(graph, 'topic', 'echo', '/joint_states', '--once', '--field',
                             'position'))[0]
        if abs(q[0] - 2e-5) < 1e-7 or time.monotonic() > t_end:
            break
        time.sleep(0.5)
    assert q[0] == pytest.approx(2e-5, abs=1e-7), q

    services = semros(graph, 'service', 'list', '-t')
    assert '/robot/stop [std_srvs/srv/Trigger]' in services.splitlines()
    assert semros(graph, 'service', 'type', '/robot/enable').strip() == 'std_srvs/srv/SetBool'
    answer = semros(graph, 'service', 'call', '/robot/stop', 'std_srvs/srv/Trigger')
    assert yaml.safe_load(answer.split('response:\n', 1)[1]) == {'success': True,
                                                                 'message': 'all axes halted'}

    names = semros(graph, 'param', 'list', '/robot_driver_node').split()
    assert 'command_timeout' in names and 'publish_rate' in names
    assert semros(graph, 'param', 'get', '/robot_driver_node', 'publish_rate').strip() == \
        'Double value is: 200.0'
    described = semros(graph, 'param', 'describe', '/robot_driver_node', 'command_timeout')
    assert 'Read only: true' in described and 'Max value: 1.0' in described
    refused = semros(graph, 'param', 'set', '/robot_driver_node', 'command_timeout', '0.5',
                     code=2)
    assert 'read-only' in refused
    dump = yaml.safe_load(semros(graph, 'param', 'dump', '/robot_driver_node'))
    assert dump['/robot_driver_node']['ros__parameters']['publish_rate'] == 200.0

    assert '/robot_driver_node' in semros(graph, 'node', 'list').split()
    node = semros(graph, 'node', 'info', '/robot_driver_node')
    assert '/velocity_controller/commands: std_msgs/msg/Float64MultiArray' in node

    bag = tmp_path / 'bag'
    rec = graph.processes.start('recorder', [SEMROS, 'bag', 'record', str(bag), '/joint_states'])
    # recording once it says so (the bag's directory comes first: a fresh clone's suite
    # beside a busy loop stopped the recorder 12 ms after its "recording", 0 messages)
    t_end = time.monotonic() + 60
    while 'recording /joint_states' not in rec.log_text() and time.monotonic() < t_end:
        time.sleep(0.2)
    time.sleep(3.0)
    stopped = rec.stop(timeout=20)
    assert stopped.signal_used == 'SIGINT' and stopped.returncode == 0, rec.log_text()
    summary = semros(graph, 'bag', 'info', str(bag))
    assert '/joint_states' in summary, summary
    driver.stop()
    # played back (once a subscriber has matched), it is what a subscriber sees
    player = graph.processes.start('player', [SEMROS, 'bag', 'play', str(bag),
                                              '--wait-for-subscribers', '30'])
    echoed = documents(semros(graph, 'topic', 'echo', '/joint_states',
                              'sensor_msgs/msg/JointState', '--once', '--timeout', '30'))
    assert echoed and echoed[0]['name'][0] == 'j1'
    assert player.wait(60) == 0, player.log_text()


def test_mistakes_are_one_line_and_exit_codes_say_what_happened(graph):
    assert 'no interface foo/msg/Bar is installed' in semros(
        graph, 'topic', 'echo', '/x', 'foo/msg/Bar', '--once', code=2)
    assert "has no field 'dta'" in semros(
        graph, 'topic', 'pub', '/x', 'std_msgs/msg/Float64MultiArray', '{dta: [1]}', '--once',
        code=2)
    assert 'no message on /nothing within 1 s' in semros(
        graph, '--spin-time', '0.2', 'topic', 'echo', '/nothing', 'sensor_msgs/msg/Range',
        '--timeout', '1', code=1)
    assert 'is not available within 1 s' in semros(
        graph, '--spin-time', '0.2', 'service', 'call', '/none', 'std_srvs/srv/Trigger',
        '--timeout', '1', code=1)
    assert 'not found' in semros(graph, '--spin-time', '0.2', 'param', 'list', '/nobody',
                                 code=2, timeout=60)
