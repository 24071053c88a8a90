"""The open-loop validation as a ROS-free procedure: its steps, in order, carried out by a
stand-in for the node that plays each run's trajectory into a ValidationRun."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers.procedures import carry_out as answered_by

from calibration_node.point_link import PAPER_RANGES
from calibration_node.validation import (
    ValidationFailed,
    ValidationRun,
    ValidationSettings,
    open_loop_validation,
)
from sem_core.kinematics import KinematicModel

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
TRUE = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
SETTINGS = ValidationSettings(np.asarray(PAPER_RANGES), 60.0, NOMINAL.play, 0.0131, 0.0044,
                              0.0349)


def carry_out(procedure, follow: bool = True):
    """Every step's kind, and the procedure's result; a run's joints follow its trajectory
    (or stand still when ``follow`` is false)."""
    def answer(step):
        if step.kind == 'take_up_play':
            return np.zeros(6)
        if step.kind == 'run':
            name, trajectory = step.value
            run = ValidationRun(name, 0.0)
            for _, q in trajectory:
                run.joints(q if follow else trajectory[0][1])
            return run
        return None
    return answered_by(procedure, answer)


def test_the_validation_runs_each_model_after_taking_up_the_play():
    """Prepared, moved back to the centre by the calibrated model in 10° legs, then per model:
    re-centred, servo and tracking off, the play taken up, the run (one period of sinusoids
    over the ranges, led by half the play at the stages' reversals), tracking on again."""
    models = [('calibrated', TRUE), ('nominal', NOMINAL)]
    start = np.array([0, 0, 0, 0.02, 0.0, 0.3])
    proc = open_loop_validation(models, start, np.zeros(3), SETTINGS)
    first = next(proc)
    assert first.kind == 'prepare' and first.value is False
    move = proc.send(None)
    assert move.kind == 'move_to'
    theta, model, leg, speed = move.value
    np.testing.assert_allclose(theta, 0.0)
    assert model is TRUE and leg == pytest.approx(math.radians(10.0)) and speed == 0.0349
    kinds, runs = carry_out(proc)
    per_model = ['recentre', 'servo', 'track', 'take_up_play', 'run', 'track', 'wait_depths']
    assert kinds == [*per_model, 'ensure_reference', *per_model]
    assert [r.name for r in runs] == ['calibrated', 'nominal']
    assert runs[0].revolute_span() == pytest.approx(float(np.max(PAPER_RANGES)), rel=0.02)


def test_no_move_when_at_the_centre_and_no_tracking_steps_without_autofocus():
    s = ValidationSettings(**{**SETTINGS.__dict__, 'use_autofocus': False})
    kinds, runs = carry_out(open_loop_validation([('nominal', NOMINAL)], np.zeros(6),
                                                 np.zeros(3), s))
    assert kinds == ['prepare', 'recentre', 'servo', 'take_up_play', 'run']
    assert len(runs) == 1


def test_a_run_the_robot_did_not_follow_fails_the_validation():
    with pytest.raises(ValidationFailed, match='did not follow the calibrated run'):
        carry_out(open_loop_validation([('calibrated', TRUE)], np.zeros(6), np.zeros(3),
                                       SETTINGS), follow=False)
