"""Messages to YAML and back as semros prints and reads them (no ROS graph)."""

from __future__ import annotations

import pytest
import yaml

from sem_ros.message_yaml import TypeNameError, field, fill, interface, to_data, to_yaml


def test_a_nested_message_round_trips_through_yaml():
    Status = interface('diagnostic_msgs/msg/DiagnosticStatus')
    KeyValue = interface('diagnostic_msgs/KeyValue')             # the short form too
    msg = Status(level=b'\x02', name='/autofocus_node', message='failed: timeout',
                 values=[KeyValue(key='frames', value='12')])
    data = to_data(msg)
    assert data == {'level': 2, 'name': '/autofocus_node', 'message': 'failed: timeout',
                    'hardware_id': '', 'values': [{'key': 'frames', 'value': '12'}]}
    again = fill(Status(), {k: v for k, v in yaml.safe_load(to_yaml(data)).items()
                            if k != 'level'})
    assert again.values[0].value == '12' and again.message == 'failed: timeout'
    assert field(data, 'values.0.key') == 'frames'
    with pytest.raises(KeyError, match='no field'):
        field(data, 'values.0.nothing')


def test_numbers_go_into_float_fields_and_unknown_fields_are_refused():
    JointState = interface('sensor_msgs/msg/JointState')
    msg = fill(JointState(), yaml.safe_load('{header: {stamp: {sec: 3}}, position: [1, 2e-6, '
                                            '0.5], name: [j1, j2, j3]}'))
    assert list(msg.position) == [1.0, 2e-6, 0.5] and msg.header.stamp.sec == 3
    assert to_yaml(to_data(msg)).splitlines()[5] == 'name: [j1, j2, j3]'
    with pytest.raises(ValueError, match="no field 'postion'"):
        fill(JointState(), {'postion': [1.0]})
    with pytest.raises(ValueError, match='does not fit'):
        fill(JointState(), {'position': ['a']})
    Trigger = interface('std_srvs/srv/Trigger', 'srv')
    assert to_data(Trigger.Response(success=True)) == {'success': True, 'message': ''}
    for bad in ('nothing/msg/Here', 'sensor_msgs', 'std_srvs/srv/Nope'):
        with pytest.raises(TypeNameError):
            interface(bad, 'srv' if '/srv/' in bad else 'msg')
