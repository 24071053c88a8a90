"""The kinematic model: FK against an independent numpy product, Jacobian, exact IK, files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from sem_core.kinematics import KinematicModel, ModelError

ROOT = Path(__file__).resolve().parents[1]
NOMINAL = KinematicModel.load(ROOT / 'config' / 'robot_nominal.yaml')
TRUE = KinematicModel.load(ROOT / 'config' / 'robot_true.yaml')


def homogeneous(R=None, p=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    if R is not None:
        m[:3, :3] = R
    m[:3, 3] = p
    return m


def rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def numpy_fk(model_file: Path, q) -> np.ndarray:
    """The paper's product of Khalil–Kleinfinger transforms, from the YAML, in plain numpy."""
    import yaml
    doc = yaml.safe_load(model_file.read_text())
    M = np.eye(4)
    for jd, qi in zip(doc['joints'], q, strict=True):
        theta = jd['theta'] + (qi if jd['type'] == 'revolute' else 0.0)
        r = jd['r'] + (qi if jd['type'] == 'prismatic' else 0.0)
        M = (M @ homogeneous(rot(1, jd['beta'])) @ homogeneous(rot(0, jd['alpha']))
             @ homogeneous(p=(jd['d'], 0, 0)) @ homogeneous(rot(2, theta))
             @ homogeneous(p=(0, 0, r)))
    return M @ homogeneous(p=doc['tool'])


def random_configurations(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lin = rng.uniform(-6e-3, 6e-3, (n, 3))
    gonio = rng.uniform(-math.radians(10), math.radians(10), (n, 2))
    rot6 = rng.uniform(-math.pi, math.pi, (n, 1))
    return np.hstack([lin, gonio, rot6])


@pytest.mark.parametrize('name', ['robot_nominal', 'robot_true'])
def test_fk_matches_independent_numpy_product(name):
    path = ROOT / 'config' / f'{name}.yaml'
    model = KinematicModel.load(path)
    worst_p = worst_r = 0.0
    for q in random_configurations(200):
        ref = numpy_fk(path, q)
        pose = model.tcp_pose(q)
        worst_p = max(worst_p, np.abs(pose.translation - ref[:3, 3]).max())
        worst_r = max(worst_r, np.abs(pose.rotation - ref[:3, :3]).max())
    assert worst_p <= 1e-12 and worst_r <= 1e-12, (worst_p, worst_r)


def test_jacobian_matches_finite_differences():
    q = random_configurations(1, seed=4)[0]
    J = TRUE.jacobian(q)
    h = 1e-7
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        dp = (TRUE.tcp_position(q + dq) - TRUE.tcp_position(q - dq)) / (2 * h)
        np.testing.assert_allclose(J[:3, i], dp, atol=1e-8)
        R1, R0 = TRUE.tcp_pose(q + dq).rotation, TRUE.tcp_pose(q - dq).rotation
        w = pin.log3(R1 @ R0.T) / (2 * h)
        np.testing.assert_allclose(J[3:, i], w, atol=1e-7)


def test_inverse_position_is_exact_and_affine():
    for q in random_configurations(50, seed=7):
        target = TRUE.tcp_position(q) + np.array([30e-6, -20e-6, 10e-6])
        sol = TRUE.inverse_position(target, q)
        np.testing.assert_array_equal(sol[3:], q[3:])
        assert np.abs(TRUE.tcp_position(sol) - target).max() < 1e-13
    _, A = NOMINAL.prismatic_map(np.zeros(6))
    # Table I: j1 along z0, j2 along y0, j3 along -x0.
    np.testing.assert_allclose(A, [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-15)


def test_urdf_round_trip(tmp_path):
    urdf = tmp_path / 'robot.urdf'
    urdf.write_text(TRUE.to_urdf())
    model = pin.buildModelFromUrdf(str(urdf))
    data = model.createData()
    frame = model.getFrameId('tcp')
    assert model.nq == 6 and [model.names[i] for i in range(1, 7)] == TRUE.names
    worst = 0.0
    for q in random_configurations(100, seed=11):
        pin.framesForwardKinematics(model, data, q)
        worst = max(worst, np.abs(data.oMf[frame].translation - TRUE.tcp_position(q)).max())
    assert worst <= 1e-12, worst


def test_yaml_round_trip_and_errors(tmp_path):
    out = tmp_path / 'model.yaml'
    TRUE.save(out, header='round trip')
    again = KinematicModel.load(out)
    np.testing.assert_array_equal(again.parameter_vector(), TRUE.parameter_vector())
    assert out.read_text().startswith('# round trip')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('joints:\n  - {name: j1, type: spherical, beta: 0, alpha: 0, d: 0, '
                   'theta: 0, r: 0}\ntool: [0, 0, 0]\n')
    with pytest.raises(ModelError, match='prismatic or revolute'):
        KinematicModel.load(bad)
    bad.write_text('joints:\n  - {name: j1, type: prismatic, beta: 0, alpha: 0, d: 0}\n'
                   'tool: [0, 0, 0]\n')
    with pytest.raises(ModelError, match='joint j1: missing theta, r'):   # not taken as 0
        KinematicModel.load(bad)
    with pytest.raises(ModelError, match='expected 6 joint values'):
        TRUE.tcp_position([0.0] * 5)


def test_parameter_vector_round_trip():
    xi = TRUE.parameter_vector()
    assert len(xi) == 33 and len(KinematicModel.parameter_names(TRUE.names)) == 33
    back = NOMINAL.from_vector(xi)
    q = random_configurations(1, seed=2)[0]
    np.testing.assert_allclose(back.tcp_position(q), TRUE.tcp_position(q), atol=1e-15)


def test_nominal_and_true_models_differ_by_millimetres():
    q = np.zeros(6)
    gap = np.linalg.norm(NOMINAL.tcp_position(q) - TRUE.tcp_position(q))
    assert 1e-3 < gap < 3e-3
