"""The fibsem backend against OpenFIBSEM's own demo microscope, through the node over ROS."""

from __future__ import annotations

import pytest
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Float64MultiArray

from sem_ros.conversions import stamp_ns

pytest.importorskip('fibsem', reason='the fibsem extra is not installed (SEM_SETUP_EXTRAS)')
pytestmark = pytest.mark.graph


def test_frames_and_working_distance_through_the_demo_microscope(graph):
    image = graph.probe.subscribe('/sem/image', Image)
    state = graph.probe.subscribe('/sem/state', JointState)
    graph.probe.publisher('/sem/working_distance_cmd', Float64)     # matched when it is used
    graph.probe.publisher('/sem/stigmator_cmd', Float64MultiArray)
    proc = graph.start_node('sem_camera_node', '-p', 'backend:=fibsem',
                            '-p', 'fibsem_manufacturer:=Demo', '-p', 'width:=128',
                            '-p', 'height:=96', '-p', 'dwell_time:=1e-7',
                            '-p', 'magnification:=5000.0',
                            '-p', 'fibsem_stigmator_scale:=1e4')
    image.wait_count(2, timeout=120)
    msg = image.messages[-1]
    assert (msg.width, msg.height, msg.encoding) == (128, 96, 'mono8')
    s = dict(zip(state.messages[-1].name, state.messages[-1].position, strict=True))
    assert s['working_distance'] == pytest.approx(9.6e-3)
    assert s['magnification'] == pytest.approx(5000.0)
    assert s['pixel_size'] == pytest.approx(0.29 / 5000.0 / 128)
    assert {stamp_ns(m.header.stamp) for m in image.messages} <= \
        {stamp_ns(m.header.stamp) for m in state.messages} | {stamp_ns(msg.header.stamp)}

    graph.probe.wait_for_subscriber('/sem/working_distance_cmd')
    graph.probe.publish('/sem/working_distance_cmd', Float64(data=5.5e-3))
    state.wait(lambda m: dict(zip(m.name, m.position, strict=True))['working_distance']
               == pytest.approx(5.5e-3), timeout=60, what='a state at the new working distance')
    graph.probe.publish('/sem/working_distance_cmd', Float64(data=0.2))   # beyond wd_max
    # the stigmator through OpenFIBSEM's `stigmation`, 1e4 of its units per metre
    graph.probe.wait_for_subscriber('/sem/stigmator_cmd')
    graph.probe.publish('/sem/stigmator_cmd', Float64MultiArray(data=[2e-6, -3e-6]))
    state.wait(lambda m: [dict(zip(m.name, m.position, strict=True))[k]
                          for k in ('stigmator_x', 'stigmator_y')]
               == pytest.approx([2e-6, -3e-6]), timeout=60, what='a state with the stigmator')
    assert proc.running()


def test_the_demo_microscope_is_used_only_when_named(graph):
    """``backend:=fibsem`` alone imaged fibsem's Demo microscope while /sem/status said
    ``scene: sphere``: now it names the manufacturers it needs one of, exit 2."""
    proc = graph.start_node('sem_camera_node', '-p', 'backend:=fibsem')
    assert proc.wait(30) == 2
    assert 'backend fibsem needs fibsem_manufacturer: Thermo, Tescan, Demo' in \
        proc.log_text(), proc.log_text()
