"""The run report's series and plots from a bag written here (no ROS process)."""

from __future__ import annotations

import numpy as np

from sem_core.bag import BagWriter, message_class, serialize
from sem_experiments.run_report import RunSeries, write_run_plots

T = {name: message_class(name) for name in (
    'builtin_interfaces/msg/Time', 'std_msgs/msg/Header', 'rosgraph_msgs/msg/Clock',
    'sensor_msgs/msg/JointState', 'sensor_msgs/msg/Image', 'sensor_msgs/msg/Range',
    'diagnostic_msgs/msg/DiagnosticStatus', 'diagnostic_msgs/msg/KeyValue',
    'geometry_msgs/msg/Vector3Stamped', 'geometry_msgs/msg/Vector3')}


def stamp(t: float):
    return T['builtin_interfaces/msg/Time'](sec=int(t), nanosec=int(round(t % 1 * 1e9)))


def header(t: float):
    return T['std_msgs/msg/Header'](stamp=stamp(t), frame_id='sem_image')


def write_bag(path, frames=10):
    """A run of ``frames`` frames 0.5 s apart starting at ROS time 100 s, recorded on a wall
    clock that starts at 5 000 s and runs at a quarter of ROS time's rate."""
    def wall_ns(t):
        return int((5000.0 + (t - 100.0) / 4) * 1e9)

    topics = {'/clock': 'rosgraph_msgs/msg/Clock', '/sem/state': 'sensor_msgs/msg/JointState',
              '/sem/image': 'sensor_msgs/msg/Image', '/autofocus/depth': 'sensor_msgs/msg/Range',
              '/autofocus/status': 'diagnostic_msgs/msg/DiagnosticStatus',
              '/visual_servo/error': 'geometry_msgs/msg/Vector3Stamped'}
    with BagWriter(path) as w:
        for topic, msgtype in topics.items():
            w.add_topic(topic, msgtype)

        def put(topic, t, msg):
            w.write(topic, wall_ns(t), serialize(msg, topics[topic]))
        for k in range(frames):
            t = 100.0 + 0.5 * k
            put('/clock', t, T['rosgraph_msgs/msg/Clock'](clock=stamp(t)))
            wd = 9.6e-3 + k * 1e-6
            put('/sem/state', t, T['sensor_msgs/msg/JointState'](
                header=header(t), name=['working_distance', 'magnification'],
                position=np.array([wd, 4000.0]), velocity=np.zeros(0), effort=np.zeros(0)))
            img = np.full((8, 12), k, np.uint8)
            put('/sem/image', t, T['sensor_msgs/msg/Image'](
                header=header(t), height=8, width=12, encoding='mono8', is_bigendian=0,
                step=12, data=img.ravel()))
            put('/autofocus/depth', t, T['sensor_msgs/msg/Range'](
                header=header(t), radiation_type=1, field_of_view=0.0, min_range=3e-3,
                max_range=5e-2, range=wd - 2e-6, variance=0.0))
            kv = T['diagnostic_msgs/msg/KeyValue']
            put('/autofocus/status', t + 0.2, T['diagnostic_msgs/msg/DiagnosticStatus'](
                level=0, name='autofocus_node', message='tracking', hardware_id='',
                values=[kv(key='sharpness', value=f'{100.0 + k}'),
                        kv(key='frames', value=str(k))]))
            put('/visual_servo/error', t, T['geometry_msgs/msg/Vector3Stamped'](
                header=header(t), vector=T['geometry_msgs/msg/Vector3'](
                    x=3e-6 / (k + 1), y=0.0, z=float('nan'))))


def test_series_in_ros_time_and_plots(tmp_path):
    write_bag(tmp_path / 'bag')
    run = RunSeries.from_bag(tmp_path / 'bag', n_frames=4)
    assert run.t0 == 100.0
    assert len(run.wd) == len(run.depth) == len(run.servo) == len(run.sharpness) == 10
    # the unstamped status: its reception (wall) time mapped through /clock to ROS time
    t = np.array([s[0] for s in run.sharpness])
    assert np.allclose(t, 100.2 + 0.5 * np.arange(10), atol=1e-6)
    assert [s[1] for s in run.sharpness] == [100.0 + k for k in range(10)]
    # four frames evenly spaced over ten: the first and the last among them
    assert [int(img[0, 0]) for _, img in run.frames] == [0, 3, 6, 9]
    drawn = write_run_plots(run, tmp_path / 'report')
    assert [name for _, name in drawn] == ['focus.png', 'servo_error.png', 'frames.png']
    for _, name in drawn:
        assert (tmp_path / 'report' / name).stat().st_size > 1000


def test_a_bag_without_those_topics_draws_nothing(tmp_path):
    with BagWriter(tmp_path / 'bag') as w:
        w.add_topic('/other', 'sensor_msgs/msg/Range')
    run = RunSeries.from_bag(tmp_path / 'bag')
    assert write_run_plots(run, tmp_path / 'report') == []


def test_the_calibration_report_names_each_figure_and_its_target(tmp_path):
    from sem_experiments.calibration import write_report

    write_bag(tmp_path / 'bag')
    summary = {'frames_to_focus': 7, 'configurations_used': 48, 'configurations_requested': 50,
               'configurations_skipped': 0, 'rms_residual_m': 3.7e-7, 'holdout_rms_m': 4.1e-7,
               'open_loop_max_error_nominal_m': 9.4094e-4,
               'open_loop_max_error_calibrated_m': 7.3e-7, 'acquisition_wall_s': 237.4,
               'solve_s': float('nan'), 'real_time_factor': 6.0, 'wall_s': 303.0,
               'clock_held_s': 4.0}
    text = write_report(tmp_path, summary).read_text()
    assert '| figure | value | target |' in text
    assert '| open-loop max error, calibrated model (truth) | 0.73 µm | ≤ 1 µm' in text
    assert '| acquisition wall time | 237 s | ≤ 300 s at real-time factor 10' in text
    assert '| solve time | – | ≤ 0.5 s for 50 configurations |' in text   # not measured
    assert '| wall time | 303 s | ≤ 600 s with the set-up |' in text
    assert '![Sharpness and working distance](focus.png)' in text
    summary['solve_s'] = 0.0456
    assert '| solve time | 0.046 s |' in write_report(tmp_path, summary).read_text()


def test_frames_before_the_clock_and_a_run_from_far_are_drawn_on_their_own_scale(tmp_path):
    """A first frame stamped 0 (ROS time before the first /clock) is left out, so the time
    axis starts at the first frame after it (it ran to 1.8·10⁹ s); a run that comes from
    8 mm away is drawn around its final WD on the µm scale of its last half, with the whole
    run as an overview; the frames carry their state's pixel size for their scale bars."""
    from sem_experiments.run_report import _wd_window
    with BagWriter(tmp_path / 'bag') as w:
        for topic, kind in (('/sem/state', 'sensor_msgs/msg/JointState'),
                            ('/sem/image', 'sensor_msgs/msg/Image')):
            w.add_topic(topic, kind)
        for k, t in enumerate([0.0] + [1.8e9 + 0.5 * k for k in range(20)]):
            wd = 9.6e-3 + 8e-3 * 0.5 ** k if k < 14 else 9.6e-3 + (k % 2) * 1e-6
            w.write('/sem/state', int(5e9 + k * 1e8), serialize(T['sensor_msgs/msg/JointState'](
                header=header(t), name=['working_distance', 'pixel_size'],
                position=np.array([wd, 68e-9]), velocity=np.zeros(0), effort=np.zeros(0)),
                'sensor_msgs/msg/JointState'))
            w.write('/sem/image', int(5e9 + k * 1e8), serialize(T['sensor_msgs/msg/Image'](
                header=header(t), height=8, width=12, encoding='mono8', is_bigendian=0,
                step=12, data=np.zeros(96, np.uint8)), 'sensor_msgs/msg/Image'))
    run = RunSeries.from_bag(tmp_path / 'bag', n_frames=3)
    assert run.t0 == 1.8e9 and all(t > 0 for t, _ in run.wd) and len(run.wd) == 20
    assert all(run.pixel_size[t] == 68e-9 for t, _ in run.frames)
    lo, hi, off_scale = _wd_window(run, run.wd[-1][1])
    print(f'WD panel {lo:.1f} to {hi:.1f} µm; earlier samples off that scale: {off_scale}')
    assert hi - lo < 20 and off_scale
    assert [n for _, n in write_run_plots(run, tmp_path / 'rep')] == ['focus.png', 'frames.png']


def test_a_failed_run_has_a_report_of_what_ran_where_it_stopped_and_why(tmp_path, monkeypatch):
    import sem_experiments
    monkeypatch.setitem(sem_experiments.EXPERIMENTS, 'failing',
                        ('helpers.failing_experiment', 'records, then fails'))
    monkeypatch.setattr(sem_experiments, 'SAID', [])
    from helpers import failing_experiment
    monkeypatch.setattr(failing_experiment, 'add_arguments', lambda p: p.set_defaults(
        bag_writer=write_bag))
    out = tmp_path / 'run'
    assert sem_experiments.main(['failing', '--out', str(out)]) == 1
    report = (out / 'report' / 'experiment.md').read_text()
    print(report)
    assert report.startswith('# failing experiment (FAILED): run')
    assert '- why: acquisition: visual servo: lost' in report
    assert 'acquisition: 3/50 configurations' in report.split('- where:')[1].splitlines()[0]
    assert '| frames_to_focus | 7 |' in report
    assert '![Sharpness and working distance](bag/focus.png)' in report
    assert (out / 'report' / 'bag' / 'focus.png').is_file()
