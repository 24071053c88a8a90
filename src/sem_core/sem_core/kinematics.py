"""The kinematic model of the 3P3R micro-robot (Khalil–Kleinfinger), built on Pinocchio.

Joint i is the transform rot(y, β) · rot(x, α) · trans(x, d) · rot(z, θ) · trans(z, r), the
joint value adding to r (prismatic) or θ (revolute) times the joint's ``gain`` (1 unless a
calibration found a stage's encoder scale off: the stage moves gain × its reading); the tool
(TCP) is trans(x_t, y_t, z_t) in the last joint frame. In Pinocchio each joint is a fixed placement
rot(y, β) rot(x, α) trans(x, d) rot(z, θ₀) trans(z, r₀) followed by a revolute or prismatic
joint about its local z (the two z motions commute), and the TCP is an operational frame of
the last joint. The one kinematic model of the project: the driver, the visual servo and the
calibration all use it. Files: the YAML schema of INTERFACES.md (radians, metres).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin
import yaml

from sem_core.transforms import rot_x, rot_y, rot_z, rpy_matrix
from sem_core.yamlfile import write_yaml

__all__ = ['JointParams', 'KinematicModel', 'ModelError', 'kk_transform']

PARAMS = ('beta', 'alpha', 'd', 'theta', 'r')


class ModelError(ValueError):
    """A model file or model data that cannot be used; the message says where."""


def kk_transform(beta: float, alpha: float, d: float, theta: float, r: float) -> pin.SE3:
    """rot(y, β) · rot(x, α) · trans(x, d) · rot(z, θ) · trans(z, r) as an SE3."""
    R1 = rot_y(beta) @ rot_x(alpha)
    p = R1 @ np.array([d, 0.0, 0.0])
    R = R1 @ rot_z(theta)
    return pin.SE3(R, p + R @ np.array([0.0, 0.0, r]))


@dataclass(frozen=True)
class JointParams:
    name: str
    type: str                 # 'prismatic' or 'revolute'
    beta: float = 0.0
    alpha: float = 0.0
    d: float = 0.0
    theta: float = 0.0        # offset added to the joint value for a revolute joint
    r: float = 0.0            # offset added to the joint value for a prismatic joint
    gain: float = 1.0         # the joint moves by gain × its value

    def placement(self) -> pin.SE3:
        return kk_transform(self.beta, self.alpha, self.d, self.theta, self.r)


@dataclass
class KinematicModel:
    """The robot as a file describes it: the chain and its TCP, and the two facts about the
    robot that every node needs with it (one source for each): ``backlash``, the play between
    each drive (its encoder) and its axis [m or rad per joint; zeros when not given], and
    ``base_camera_rpy``, the rotation of the camera (SEM image) frame in the robot base
    (roll, pitch, yaw [rad], R = Rz·Ry·Rx; None when the file does not say). Joint names are
    the chain's."""

    joints: list[JointParams]
    tool: np.ndarray                          # TCP in the last joint frame [m]
    extra: dict = field(default_factory=dict)  # e.g. the calibration section of a file
    backlash: np.ndarray | None = None
    base_camera_rpy: np.ndarray | None = None

    def __post_init__(self):
        self.tool = np.asarray(self.tool, dtype=float)
        if self.tool.shape != (3,) or not np.all(np.isfinite(self.tool)):
            raise ModelError(f'tool must be 3 finite numbers, got {self.tool!r}')
        play = np.zeros(len(self.joints)) if self.backlash is None else \
            np.asarray(self.backlash, dtype=float)
        if play.shape != (len(self.joints),) or not np.all(np.isfinite(play)) or \
                np.any(play < 0):
            raise ModelError(f'backlash must be {len(self.joints)} finite numbers >= 0, got '
                             f'{self.backlash!r}')
        self.backlash = play
        if self.base_camera_rpy is not None:
            rpy = np.asarray(self.base_camera_rpy, dtype=float)
            if rpy.shape != (3,) or not np.all(np.isfinite(rpy)):
                raise ModelError(f'base_camera_rpy must be 3 finite angles [rad], got '
                                 f'{self.base_camera_rpy!r}')
            self.base_camera_rpy = rpy
        for j in self.joints:
            if j.type not in ('prismatic', 'revolute'):
                raise ModelError(f'joint {j.name}: type must be prismatic or revolute')
            vals = [getattr(j, k) for k in PARAMS]
            if not all(math.isfinite(v) for v in vals):
                raise ModelError(f'joint {j.name}: non-finite parameter')
            if not (math.isfinite(j.gain) and j.gain > 0):
                raise ModelError(f'joint {j.name}: gain must be a positive number, got '
                                 f'{j.gain!r}')
        self._build()

    # -- construction ----------------------------------------------------------------

    def _build(self) -> None:
        model = pin.Model()
        model.name = 'sem_robot'
        parent = 0
        for j in self.joints:
            jm = pin.JointModelPZ() if j.type == 'prismatic' else pin.JointModelRZ()
            parent = model.addJoint(parent, jm, j.placement(), j.name)
            model.appendBodyToJoint(parent, pin.Inertia.Zero(), pin.SE3.Identity())
        self.tcp_frame = model.addFrame(pin.Frame('tcp', parent, 0, pin.SE3(np.eye(3), self.tool),
                                                  pin.FrameType.OP_FRAME))
        self.model = model
        self.data = model.createData()
        self.prismatic = [i for i, j in enumerate(self.joints) if j.type == 'prismatic']
        self.revolute = [i for i, j in enumerate(self.joints) if j.type == 'revolute']
        self.gains = np.array([j.gain for j in self.joints])

    @property
    def nq(self) -> int:
        return len(self.joints)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    def with_params(self, joints: Sequence[JointParams] | None = None,
                    tool: npt.ArrayLike | None = None) -> KinematicModel:
        return KinematicModel(list(joints if joints is not None else self.joints),
                              np.array(tool if tool is not None else self.tool), dict(self.extra),
                              self.backlash, self.base_camera_rpy)

    @property
    def play(self) -> np.ndarray:
        """``backlash`` as an array (zeros when the file gave none)."""
        assert self.backlash is not None              # __post_init__ sets it
        return self.backlash

    def R_base_cam(self) -> np.ndarray:
        """The camera frame's rotation in the robot base (from ``base_camera_rpy``)."""
        if self.base_camera_rpy is None:
            raise ModelError('the model file does not say how the camera sits in the robot '
                             'base (base_camera_rpy)')
        r, p, y = (float(v) for v in self.base_camera_rpy)
        return rpy_matrix(r, p, y)

    def with_gains(self, gains: npt.ArrayLike) -> KinematicModel:
        """The same model with these joint gains (one per joint)."""
        g = np.asarray(gains, dtype=float)
        if g.shape != (self.nq,):
            raise ModelError(f'expected {self.nq} gains, got shape {g.shape}')
        return self.with_params([replace(j, gain=float(gj))
                                 for j, gj in zip(self.joints, g, strict=True)])

    def parameter_vector(self) -> np.ndarray:
        """[β1, α1, d1, θ1, r1, …, β6 … r6, x_t, y_t, z_t] (36 values for 6 joints)."""
        return np.array([getattr(j, k) for j in self.joints for k in PARAMS] + list(self.tool))

    @staticmethod
    def parameter_names(joint_names: Sequence[str]) -> list[str]:
        return [f'{n}.{k}' for n in joint_names for k in PARAMS] + ['tool.x', 'tool.y', 'tool.z']

    def from_vector(self, xi: npt.ArrayLike) -> KinematicModel:
        x = np.asarray(xi, dtype=float)
        n = len(PARAMS)
        joints = []
        for i, j in enumerate(self.joints):
            values: dict[str, Any] = {k: float(x[i * n + m]) for m, k in enumerate(PARAMS)}
            joints.append(replace(j, **values))
        return self.with_params(joints, x[n * len(self.joints):])

    # -- kinematics ------------------------------------------------------------------

    def _q(self, q: npt.ArrayLike) -> np.ndarray:
        out = np.asarray(q, dtype=float)
        if out.shape != (self.nq,):
            raise ModelError(f'expected {self.nq} joint values, got shape {out.shape}')
        return out

    def _pin(self, q: npt.ArrayLike) -> np.ndarray:
        """Pinocchio's configuration: the joint values times their gains."""
        return self._q(q) * self.gains

    def tcp_pose(self, q: npt.ArrayLike) -> pin.SE3:
        """TCP frame in the base frame."""
        pin.framesForwardKinematics(self.model, self.data, self._pin(q))
        return pin.SE3(self.data.oMf[self.tcp_frame])

    def tcp_position(self, q: npt.ArrayLike) -> np.ndarray:
        return self.tcp_pose(q).translation.copy()

    def jacobian(self, q: npt.ArrayLike) -> np.ndarray:
        """6×n frame Jacobian of the TCP with respect to the joint values: rows (v, ω) in
        the base frame, at the TCP."""
        J = pin.computeFrameJacobian(self.model, self.data, self._pin(q), self.tcp_frame,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return J * self.gains

    def prismatic_map(self, q: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(c, A) with TCP position = c + A · q_prismatic for the revolute values in ``q``.

        A holds the (constant) prismatic axes, the translational Jacobian columns.
        """
        q0 = self._q(q).copy()
        A = self.jacobian(q0)[:3, self.prismatic]
        q0[self.prismatic] = 0.0
        return self.tcp_position(q0), A

    def inverse_position(self, target: npt.ArrayLike, q: npt.ArrayLike) -> np.ndarray:
        """Joints that put the TCP at ``target`` with the revolute joints of ``q`` (exact)."""
        c, A = self.prismatic_map(q)
        out = self._q(q).copy()
        out[self.prismatic] = np.linalg.solve(A, np.asarray(target, dtype=float) - c)
        return out

    # -- files ---------------------------------------------------------------------------

    @staticmethod
    def load(path: str | Path) -> KinematicModel:
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
            return KinematicModel.from_dict(doc)
        except (OSError, yaml.YAMLError) as exc:
            raise ModelError(f'{path}: {exc}') from None
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f'{path}: {exc}') from None

    @staticmethod
    def from_dict(doc: dict) -> KinematicModel:
        joints = []
        for k, jd in enumerate(doc['joints']):
            unknown = set(jd) - {'name', 'type', 'gain', *PARAMS}
            if unknown:
                raise ModelError(f'joint {k}: unknown keys {sorted(unknown)}')
            missing = [p for p in PARAMS if p not in jd]
            if missing:                 # a parameter left out is not 0: say so
                raise ModelError(f'joint {jd.get("name", k)}: missing {", ".join(missing)} '
                                 f'(each joint needs {", ".join(PARAMS)})')
            joints.append(JointParams(str(jd['name']), str(jd['type']),
                                      **{p: float(jd[p]) for p in PARAMS},
                                      gain=float(jd.get('gain', 1.0))))
        extra = {k: v for k, v in doc.items()
                 if k not in ('joints', 'tool', 'backlash', 'base_camera_rpy')}
        return KinematicModel(joints, np.array(doc['tool'], dtype=float), extra,
                              doc.get('backlash'), doc.get('base_camera_rpy'))

    def to_dict(self) -> dict:
        doc = {'joints': [{'name': j.name, 'type': j.type,
                           **{p: float(getattr(j, p)) for p in PARAMS},
                           **({'gain': float(j.gain)} if j.gain != 1.0 else {})}
                          for j in self.joints],
               'tool': [float(v) for v in self.tool]}
        if np.any(self.play > 0):
            doc['backlash'] = [float(v) for v in self.play]
        if self.base_camera_rpy is not None:
            doc['base_camera_rpy'] = [float(v) for v in self.base_camera_rpy]
        doc.update(self.extra)
        return doc

    def save(self, path: str | Path, header: str = '') -> None:
        write_yaml(path, self.to_dict(), header, flow=True)

    def to_urdf(self, limits: dict[str, tuple[float, float]] | None = None,
                name: str = 'sem_robot') -> str:
        """URDF of the chain: one link per joint, the TCP as a fixed joint and link."""
        if np.any(self.gains != 1.0):
            raise ModelError('URDF has no joint gains: this model has gains '
                             f'{self.gains.tolist()}')
        robot = ET.Element('robot', name=name)
        ET.SubElement(robot, 'link', name='base')
        parent = 'base'
        for j in self.joints:
            M = j.placement()
            child = f'{j.name}_link'
            ET.SubElement(robot, 'link', name=child)
            joint = ET.SubElement(robot, 'joint', name=j.name, type=j.type)
            ET.SubElement(joint, 'parent', link=parent)
            ET.SubElement(joint, 'child', link=child)
            ET.SubElement(joint, 'origin', xyz=_vec(M.translation), rpy=_vec(_rpy(M.rotation)))
            ET.SubElement(joint, 'axis', xyz='0 0 1')
            lo, hi = (limits or {}).get(j.name, (-1e3, 1e3))
            ET.SubElement(joint, 'limit', lower=repr(float(lo)), upper=repr(float(hi)),
                          effort='0', velocity='0')
            parent = child
        ET.SubElement(robot, 'link', name='tcp')
        tcp = ET.SubElement(robot, 'joint', name='tcp_joint', type='fixed')
        ET.SubElement(tcp, 'parent', link=parent)
        ET.SubElement(tcp, 'child', link='tcp')
        ET.SubElement(tcp, 'origin', xyz=_vec(self.tool), rpy='0 0 0')
        ET.indent(robot)
        return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


def _vec(v) -> str:
    return ' '.join(repr(float(x)) for x in v)


def _rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    return pin.rpy.matrixToRpy(R)
