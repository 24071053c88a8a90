"""Point-link calibration without ROS: kinematics, identifiability, solver, CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration_node.point_link import (
    SIM_BEAM,
    PointLinkSolver,
    forward,
    load_dataset,
    open_loop_error,
    save_dataset,
    synthetic_dataset,
)
from sem_core.kinematics import KinematicModel, ModelError

ROOT = Path(__file__).resolve().parents[1]
TRUE = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')
NOMINAL = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
GAINS = [1.004, 0.997, 1.002, 1.0, 1.0, 1.0]      # stages moving 0.2-0.4 % off their readings

JOINTS = ['j1', 'j2', 'j3', 'j4', 'j5', 'j6']      # the robot model's joint names


def synthetic(n, seed=0):
    return synthetic_dataset(TRUE, n, seed), TRUE.tcp_position(np.zeros(6))


def open_loop(model):
    return open_loop_error(model, TRUE)


def test_point_link_kinematics_match_the_model_and_the_jacobian_is_exact():
    q, _ = synthetic(5)
    xi = np.r_[TRUE.parameter_vector(), GAINS]      # the gains last (when in ξ)
    types = [j.type for j in TRUE.joints]
    x, J = forward(xi, types, q, jacobian=True)
    for i in range(len(q)):
        np.testing.assert_allclose(x[i], TRUE.with_gains(GAINS).tcp_position(q[i]), atol=1e-12)
        np.testing.assert_allclose(forward(xi[:-6], types, q[i])[0], TRUE.tcp_position(q[i]),
                                   atol=1e-12)
    h = 1e-7
    for k in range(len(xi)):
        d = np.zeros_like(xi)
        d[k] = h
        num = (forward(xi + d, types, q) - forward(xi - d, types, q)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], num, atol=1e-7)


def test_calibration_predicts_held_out_positions_within_a_micrometre():
    q, _ = synthetic(50)
    res = PointLinkSolver(NOMINAL).solve(q)
    nominal_err = open_loop(NOMINAL)
    calibrated_err = open_loop(res.model)
    print(f'{int(res.identifiable.sum())} of {len(res.names)} identifiable, condition '
          f'{res.condition:.3g}; spread {res.nominal_spread * 1e6:.1f} -> '
          f'{res.spread * 1e6:.3f} µm; held-out {res.holdout * 1e6:.3f} µm; open loop '
          f'{nominal_err * 1e6:.1f} -> {calibrated_err * 1e6:.3f} µm; {res.seconds:.2f} s')
    assert nominal_err > 100e-6
    assert calibrated_err < 1e-6
    assert res.holdout < 1e-6
    # unidentifiable parameters stay exactly at nominal
    np.testing.assert_array_equal(res.xi[~res.identifiable], res.nominal[~res.identifiable])
    assert 12 <= res.identifiable.sum() <= 24


def test_weighting_finds_the_beam_and_beats_plain_least_squares():
    """Depth from focus scatters ten times more than the image: the estimated weighting
    finds that direction (the simulated beam, base x) and each scatter, and its model drifts
    less in open loop than plain least squares' on the same data."""
    errs = {'none': [], 'estimated': []}
    for seed in range(4):
        q = synthetic_dataset(TRUE, 50, seed, xy_noise=0.15e-6, z_noise=1.5e-6)
        for weighting in errs:
            res = PointLinkSolver(NOMINAL, weighting=weighting).solve(q, folds=0)
            errs[weighting].append(open_loop(res.model))
        beam = res.noise_axes[:, np.argmax(res.noise)]
        assert abs(beam @ np.array(SIM_BEAM)) > np.cos(np.radians(5)), beam
        assert sorted(res.noise)[-1] == pytest.approx(1.5e-6, rel=0.3), res.noise
        assert max(sorted(res.noise)[:2]) < 0.3e-6, res.noise
    means = {k: float(np.mean(v)) for k, v in errs.items()}
    print('open-loop error, mean of 4 data sets: ' +
          ', '.join(f'{k} {v * 1e6:.3f} µm' for k, v in means.items()))
    assert means['estimated'] < 0.85 * means['none']


def test_the_stages_constants_and_the_base_are_not_identifiable():
    q, _ = synthetic(30)
    mask, _ = PointLinkSolver(NOMINAL).identifiable(q)
    names = KinematicModel.parameter_names(NOMINAL.names)
    for name in ('j1.beta', 'j1.alpha', 'j1.d', 'j1.r', 'j2.r', 'j3.r'):
        assert not mask[names.index(name)], name


def test_an_outlier_configuration_is_rejected():
    q, _ = synthetic(40, seed=3)
    q[7, 0] += 30e-6                                  # a bad centring: 30 µm off
    res = PointLinkSolver(NOMINAL).solve(q, folds=0)
    assert not res.used[7] and res.used.sum() == 39
    assert open_loop(res.model) < 1e-6


def test_free_stage_gains_without_a_length_are_refused():
    with pytest.raises(ValueError, match='scale symmetry'):
        PointLinkSolver(NOMINAL, free_gains=True)


def test_free_stage_gains_with_a_known_length_are_calibrated():
    """A robot whose stages move 0.2-0.4 % off their readings: with the gains fixed at 1 the
    model cannot hold its TCP to a few µm; with them free and the tool's y known (it fixes the
    scale) the gains come back to 1e-4 and the open loop to the noise. Lengths that another
    free parameter can stand in for (tool.z and j6.r both along the last axis) are refused."""
    true = TRUE.with_gains(GAINS)
    q = synthetic_dataset(true, 60, seed=4)
    fixed = PointLinkSolver(NOMINAL).solve(q, folds=0)
    i = NOMINAL.parameter_names(NOMINAL.names).index('tool.y')
    known = ('tool.y', float(true.parameter_vector()[i]))
    res = PointLinkSolver(NOMINAL, free_gains=True, known_length=known).solve(q, folds=0)
    err_fixed, err = open_loop_error(fixed.model, true), open_loop_error(res.model, true)
    print(f'gains {res.model.gains.round(5).tolist()}; open loop {err_fixed * 1e6:.2f} µm with '
          f'the gains fixed, {err * 1e6:.3f} µm free')
    np.testing.assert_allclose(res.model.gains, GAINS, atol=1e-4)
    names = [n for n, ok in zip(res.names, res.identifiable, strict=True) if ok]
    assert {'j1.gain', 'j2.gain', 'j3.gain'} <= set(names) and 'tool.y' not in names
    assert 'j4.gain' not in names                    # a revolute joint's stays at nominal
    assert err < 1e-6 and err_fixed > 4 * err
    for other in ('tool.z', 'j6.r'):
        j = res.names.index(other)
        with pytest.raises(ValueError, match='does not fix the scale'):
            PointLinkSolver(NOMINAL, free_gains=True,
                            known_length=(other, float(true.parameter_vector()[j]))).solve(q)
    with pytest.raises(ValueError, match='not a length'):
        PointLinkSolver(NOMINAL, free_gains=True, known_length=('j6.alpha', 0.1))


def test_a_model_with_gains_moves_its_joints_by_gain_times_their_values(tmp_path):
    model = TRUE.with_gains(GAINS)
    q = np.array([1e-4, -2e-4, 3e-4, 0.02, -0.01, 0.3])
    np.testing.assert_allclose(model.tcp_position(q), TRUE.tcp_position(q * GAINS), atol=1e-15)
    J, h = model.jacobian(q), 1e-7
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        num = (model.tcp_position(q + d) - model.tcp_position(q - d)) / (2 * h)
        np.testing.assert_allclose(J[:3, k], num, atol=1e-8)
    p = model.tcp_position(q)
    np.testing.assert_allclose(model.tcp_position(model.inverse_position(p, q * 1.1)), p,
                               atol=1e-12)
    model.save(tmp_path / 'm.yaml')
    np.testing.assert_allclose(KinematicModel.load(tmp_path / 'm.yaml').gains, GAINS)
    with pytest.raises(ModelError, match='gain'):
        TRUE.with_gains([1.0, -1.0, 1.0, 1.0, 1.0, 1.0])


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'calibration_node.cli', *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_cli_solves_a_dataset_and_writes_model_and_report(tmp_path):
    q, _ = synthetic(30, seed=4)
    save_dataset(tmp_path / 'd.csv', q, JOINTS)
    np.testing.assert_allclose(load_dataset(tmp_path / 'd.csv', JOINTS), q)
    out = tmp_path / 'model.yaml'
    r = _cli('solve', '--dataset', str(tmp_path / 'd.csv'), '--nominal',
             str(ROOT / 'config' / 'robot_nominal.yaml'), '--out', str(out), '--report',
             str(tmp_path / 'report'))
    assert r.returncode == 0, r.stderr
    model = KinematicModel.load(out)
    assert open_loop(model) < 1e-6
    assert 'calibration' in model.extra
    text = (tmp_path / 'report' / 'report.md').read_text()
    assert '| j6.alpha' in text and (tmp_path / 'report' / 'residuals.png').stat().st_size > 0


@pytest.mark.parametrize('content,words', [
    (None, 'No such file'),
    ('j1,j2,j3,j4,j5\n0,0,0,0,0\n', 'missing column'),
    ('j1,j2,j3,j4,j5,j6\n0,0,0,0,0,nan\n', 'non-finite'),
    ('j1,j2,j3,j4,j5,j6\n0,0,0,0,0,0\n0,0,0,0.1,0,0\n', 'configurations'),
])
def test_cli_bad_inputs_exit_2_with_one_line(tmp_path, content, words):
    path = tmp_path / 'd.csv'
    if content is not None:
        path.write_text(content)
    r = _cli('solve', '--dataset', str(path), '--nominal',
             str(ROOT / 'config' / 'robot_nominal.yaml'), '--out', str(tmp_path / 'm.yaml'))
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_cli_refuses_what_it_cannot_do_before_writing_anything(tmp_path):
    """Each case used to end in a traceback (exit 1), a half-written output, or exit 0 with a
    model of 2 or 3 identifiable parameters or a held-out error of nan."""
    q, _ = synthetic(30, seed=4)
    save_dataset(tmp_path / 'd.csv', q, JOINTS)
    (tmp_path / 'header.csv').write_text('j1,j2,j3,j4,j5,j6\n')
    save_dataset(tmp_path / 'same.csv', np.tile([1e-4, 0, 0, 0.1, 0.05, 0.2], (30, 1)), JOINTS)
    save_dataset(tmp_path / 'zero.csv', np.zeros((30, 6)), JOINTS)
    (tmp_path / 'a_file').write_text('')
    (tmp_path / 'a_dir').mkdir()
    nominal = (ROOT / 'config' / 'robot_nominal.yaml').read_text()
    (tmp_path / 'no_r.yaml').write_text(nominal.replace(', r: -0.041600000000000005}', '}'))
    nom = str(ROOT / 'config' / 'robot_nominal.yaml')
    out = str(tmp_path / 'm.yaml')
    cases = [
        (['--dataset', str(tmp_path / 'header.csv'), '--nominal', nom, '--out', out],
         'no configurations'),
        (['--dataset', str(tmp_path / 'same.csv'), '--nominal', nom, '--out', out],
         'identifiable'),
        (['--dataset', str(tmp_path / 'zero.csv'), '--nominal', nom, '--out', out],
         'identifiable'),
        (['--dataset', str(tmp_path / 'd.csv'), '--nominal', nom, '--out',
          str(tmp_path / 'missing' / 'm.yaml')], 'does not exist'),
        (['--dataset', str(tmp_path / 'd.csv'), '--nominal', nom, '--out',
          str(tmp_path / 'a_dir')], 'is a directory'),
        (['--dataset', str(tmp_path / 'd.csv'), '--nominal', nom, '--out', out, '--report',
          str(tmp_path / 'a_file')], 'is a file'),
        (['--dataset', str(tmp_path / 'd.csv'), '--nominal', str(tmp_path / 'no_r.yaml'),
          '--out', out], 'missing r'),
        (['--dataset', str(tmp_path / 'd.csv'), '--nominal', nom, '--out', out,
          '--folds', '-3'], '--folds -3'),
    ]
    for args, words in cases:
        r = _cli('solve', *args)
        assert r.returncode == 2, (args, r.returncode, r.stderr[-500:])
        assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / 'm.yaml').exists(), args


def test_cli_frees_the_stage_gains_only_with_a_known_length(tmp_path):
    true = TRUE.with_gains(GAINS)
    save_dataset(tmp_path / 'd.csv', synthetic_dataset(true, 60, seed=4), JOINTS)
    y = float(true.tool[1])
    base = ['solve', '--dataset', str(tmp_path / 'd.csv'), '--nominal',
            str(ROOT / 'config' / 'robot_nominal.yaml'), '--out', str(tmp_path / 'm.yaml'),
            '--folds', '0', '--free-gains']
    r = _cli(*base, '--known-length', f'tool.y={y!r}')
    assert r.returncode == 0, r.stderr
    model = KinematicModel.load(tmp_path / 'm.yaml')
    np.testing.assert_allclose(model.gains, GAINS, atol=1e-4)
    assert model.extra['calibration']['parameters']['j1.gain']['identifiable']
    for extra, words in (([], 'scale symmetry'), (['--known-length', 'tool.y'], 'NAME=VALUE'),
                         (['--known-length', 'tool.z=0.05'], 'does not fix the scale')):
        r = _cli(*base, *extra)
        assert r.returncode == 2 and words in r.stderr, (extra, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
