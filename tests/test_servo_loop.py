"""The visual servo loop without ROS: fresh frames command, stale ones and missing joints send
one zero, a frame ahead of its joint_states waits for them, a lost object stops everything."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from test_visual_servo_laws import texture

from sem_core.kinematics import KinematicModel
from visual_servo_node.loop import ServoState
from visual_servo_node.parameters import PARAMETERS
from visual_servo_node.servo import build_law
from visual_servo_node.servo_loop import ServoLoop

ROOT = Path(__file__).resolve().parents[1]
MODEL = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
PX = 0.1e-6
T = 0.1                                     # frame period [s]


@dataclass
class FakeFrame:
    t: float
    image: np.ndarray
    state: dict


class Recorder:
    """The loop's outputs, kept."""

    def __init__(self):
        self.sent, self.said, self.objects, self.errors = [], [], [], []

    def send(self, qdot):
        self.sent.append(np.array(qdot))

    def tracked(self, frame, centre):
        self.objects.append(centre)

    def error(self, frame, error):
        self.errors.append(error)

    def warn(self, key, text):
        self.said.append(text)

    info = warning = failure = lambda self, text: self.said.append(text)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def loop_with(**overrides):
    p = {r.name: r.default for r in PARAMETERS} | {'use_depth': False, 'feed_forward': False,
                                                 'feature_radius': 80.0} | overrides
    out, clock = Recorder(), Clock()
    loop = ServoLoop('center_homography', 1, MODEL, p, out, clock,
                     lambda: np.array(p['max_velocity']), 0.0)
    return loop, out, clock, p


def servoing():
    """A centring loop with its period known (4 frames), its reference taken, enabled."""
    loop, out, clock, p = loop_with()
    for k in range(4):
        feed(loop, clock, k)
    loop.set_reference()
    loop.enable(build_law('center_homography', p, MODEL, Path('-'), Path('-')))
    return loop, out, clock


def feed(loop, clock, k, shift=(0.0, 0.0), joints=True, late=0.0):
    """Frame k (stamped k T, arriving T/2 + ``late`` after), with joint_states up to it."""
    t = k * T
    clock.t = t + T / 2 + late
    if joints:
        loop.joints(t, np.zeros(6), np.zeros(6))
    frame = FakeFrame(t, texture(shift), {'pixel_size': PX})
    if loop.frame(0, frame):
        loop.servo(0, frame)
    return frame


def test_fresh_frames_command_towards_the_reference_and_stale_ones_send_one_zero():
    loop, out, clock, p = loop_with()
    for k in range(4):                              # the period is known from 3 frames
        feed(loop, clock, k)
    assert loop.set_reference().startswith('reference at (127.5, 127.5) px')
    assert loop.enable(build_law('center_homography', p, MODEL, Path('-'), Path('-'))) == \
        'center_homography enabled'
    feed(loop, clock, 4, shift=(3.0, 0.0))          # the object 3 px right of the reference
    assert out.sent and np.any(out.sent[-1][:3]) and loop.state is ServoState.SERVOING
    assert len(out.objects) == 1 and out.objects[0][0] == pytest.approx(130.5, abs=0.3)
    n = len(out.sent)
    loop.tick()                                     # between frames: the command again
    assert len(out.sent) == n + 1 and np.allclose(out.sent[-1], out.sent[-2])
    clock.t += 1.0                                  # no frame for 1 s: stale
    loop.tick()
    assert not np.any(out.sent[-1]) and loop.last_cmd is None
    n = len(out.sent)
    loop.tick()
    assert len(out.sent) == n                       # zero once
    feed(loop, clock, 20, shift=(3.0, 0.0), late=0.5)     # a late frame: tracked, no command
    assert len(out.sent) == n and 'no command from stale frames' in out.said[-1]


def test_a_frame_ahead_of_its_joint_states_waits_for_them():
    loop, out, clock = servoing()
    n = len(out.sent)
    frame = feed(loop, clock, 10, shift=(2.0, 1.0), joints=False)   # 0.7 s past the joints
    assert len(out.sent) == n and [p[0] for p in loop.pending] == [frame]
    loop.joints(frame.t + 0.01, np.zeros(6), np.zeros(6))
    assert len(out.sent) == n + 1 and np.any(out.sent[-1]) and loop.pending == []


def test_joint_states_a_frame_behind_still_let_every_frame_command():
    """Frames every 0.5 s (the calibration's 256² at 7.5 µs), the joints 0.6 s behind them
    (the driver's /clock late on a loaded machine: beyond the 0.5 s the newest joints are
    held for): each frame waits in order for its joints and commands when they come, 0.9 s
    after its stamp, within the 1 s of two periods. (A newer frame used to replace the one
    waiting, so no frame ever commanded and the servo said nothing: a fresh clone's
    calibration test waited 180 s for a servo error.)"""
    T2 = 0.5
    loop, out, clock, p = loop_with()

    def frame(k):
        f = FakeFrame(k * T2, texture((2.0, 1.0) if k >= 4 else (0.0, 0.0)), {'pixel_size': PX})
        if loop.frame(0, f):
            loop.servo(0, f)

    for k in range(4):                               # the period known, the reference taken
        clock.t = k * T2 + 0.25
        loop.joints((k - 1) * T2 - 0.1, np.zeros(6), np.zeros(6))
        frame(k)
    loop.set_reference()
    loop.enable(build_law('center_homography', p, MODEL, Path('-'), Path('-')))
    n, errors = len(out.sent), len(out.errors)
    for k in range(4, 14):
        clock.t = k * T2 + 0.2
        loop.joints((k - 1) * T2 - 0.1, np.zeros(6), np.zeros(6))
        clock.t = k * T2 + 0.25                      # frame k: its joints more than 0.5 s off
        frame(k)
        clock.t = k * T2 + 0.4                       # joints that reach the frame before
        loop.joints((k - 1) * T2 + 0.01, np.zeros(6), np.zeros(6))
    commanded = len(out.errors) - errors
    print(f'{commanded} of 10 frames commanded, {len(loop.pending)} waiting; said: '
          f'{out.said[-1:] if out.said else None}')
    assert commanded == 9 and len(out.sent) - n == 9 and len(loop.pending) == 1
    assert all(np.any(q) for q in out.sent[n:])


def test_a_lost_object_sends_zero_and_waits_for_a_new_reference():
    loop, out, clock = servoing()
    feed(loop, clock, 4, shift=(3.0, 0.0))
    clock.t = 5 * T + T / 2
    loop.joints(5 * T, np.zeros(6), np.zeros(6))
    assert not loop.frame(0, FakeFrame(5 * T, np.full((256, 256), 90, np.uint8),
                                       {'pixel_size': PX}))
    assert loop.state is ServoState.LOST and loop.reference is None
    assert not np.any(out.sent[-1]) and 'object lost' in out.said[-1]
    message, level, values = loop.status()
    assert (message, level, values['reference']) == ('lost', 'warn', False)
    loop.fail('control law: singular')
    assert loop.status()[:2] == ('failed: control law: singular', 'error')
