"""
Robot models: a thin snake_case layer over Pinocchio.

A :class:`RobotModel` is a serial arm built from URDF (or the built-in two-link
arm of Shiller's Table 1). It exposes the *planned* joints: the actuated
one-degree-of-freedom joints (revolute, continuous, prismatic) that a request
moves. Every other actuated joint of the URDF is held still at
``hold_positions``. Joint vectors (``q``, ``qd``, ``qdd``, ``tau``) always have
one entry per planned joint, in the model's order.

Units: positions [rad] or [m], velocities [rad/s] or [m/s], efforts [N m] or [N].
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


class ModelError(ValueError):
    """A robot description, a limit or a joint selection that cannot be used."""


# Table 1 of Shiller (ICRA 1994): two links of 1.0 m, centre of mass at 0.5 m,
# 1 kg, 0.08 kg m^2 about the centre of mass, torque limits 40 and 20 N m. The
# joint axes are vertical (z) and gravity acts along -z, so gravity exerts no
# torque: the arm moves in a horizontal plane, as in the paper. The joints are continuous
# (the paper's direct-drive arm has no position limits). Velocity limits are set high
# enough never to bind on the paper's problem (the paper has none).
BUILTIN_URDF = """<?xml version="1.0"?>
<robot name="shiller_two_link">
  <link name="base"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.08"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.08"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="joint1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <axis xyz="0 0 1"/>
    <limit effort="40.0" velocity="100.0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="20.0" velocity="100.0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link2"/>
    <child link="tool"/>
    <origin xyz="1.0 0 0"/>
  </joint>
</robot>
"""

BUILTIN_TIP_FRAME = 'tool'


def example_robot_urdf(relative_path):
    """
    Path of a URDF shipped by the example-robot-data wheel, e.g.
    'panda_description/urdf/panda.urdf' or 'ur_description/urdf/ur5_robot.urdf'.
    """
    import os
    import sysconfig
    root = os.path.join(sysconfig.get_paths()['purelib'], 'cmeel.prefix', 'share',
                        'example-robot-data', 'robots')
    path = os.path.join(root, relative_path)
    if not os.path.exists(path):
        raise ModelError(f'{relative_path!r} is not in example-robot-data ({root})')
    return path


@dataclass(frozen=True)
class _Joint:
    name: str
    idx_q: int
    idx_v: int
    continuous: bool


def _one_dof_joints(pin_model):
    """The actuated 1-DoF joints of a Pinocchio model, in model order."""
    joints = []
    for jid in range(1, pin_model.njoints):
        jmodel = pin_model.joints[jid]
        if jmodel.nv != 1:
            raise ModelError(
                f'joint {pin_model.names[jid]!r} has {jmodel.nv} degrees of freedom '
                f'({jmodel.shortname()}): only revolute, continuous and prismatic joints '
                'are supported')
        joints.append(_Joint(pin_model.names[jid], jmodel.idx_q, jmodel.idx_v, jmodel.nq == 2))
    return joints


class RobotModel:
    """
    A serial arm for path planning.

    Build one with :meth:`from_urdf`, :meth:`from_urdf_file` or :meth:`builtin`.
    ``joint_names`` selects (and orders as in the model) the planned joints;
    ``hold_positions`` maps other joint names to the position they are held at
    (default 0, moved inside the joint's limits). ``gravity`` switches gravity on
    or off. ``torque_limits`` and ``velocity_limits`` override the URDF's, one
    entry per planned joint.
    """

    def __init__(self, pin_model, *, joint_names=None, hold_positions=None, gravity=True,
                 torque_limits=None, velocity_limits=None, tip_frame=None):
        self._model = pin.Model(pin_model)  # a copy: gravity is set per instance
        if not gravity:
            self._model.gravity.linear = np.zeros(3)
        self._data = self._model.createData()
        self._pool = pin.ModelPool(self._model, 1)    # batched inverse dynamics, one thread
        self.gravity = bool(gravity)
        all_joints = _one_dof_joints(pin_model)
        if not all_joints:
            raise ModelError('the robot description has no movable joint')
        by_name = {j.name: j for j in all_joints}
        if joint_names is None:
            planned = all_joints
        else:
            unknown = [n for n in joint_names if n not in by_name]
            if unknown:
                raise ModelError(
                    f'joint {unknown[0]!r} is not a movable joint of the model '
                    f'(its joints: {", ".join(by_name)})')
            wanted = set(joint_names)
            planned = [j for j in all_joints if j.name in wanted]
        self._joints = planned
        self._all_joints = all_joints
        self.joint_names = [j.name for j in planned]
        self.n = len(planned)
        self._iv = np.array([j.idx_v for j in planned], dtype=int)

        lower = np.array([pin_model.lowerPositionLimit[j.idx_q] for j in planned])
        upper = np.array([pin_model.upperPositionLimit[j.idx_q] for j in planned])
        cont = np.array([j.continuous for j in planned], dtype=bool)
        lower[cont] = -np.inf
        upper[cont] = np.inf
        self.position_lower = lower
        self.position_upper = upper
        self.torque_limits = self._limits('torque_limits', torque_limits,
                                          pin_model.effortLimit[self._iv])
        self.velocity_limits = self._limits('velocity_limits', velocity_limits,
                                            pin_model.velocityLimit[self._iv])

        hold = dict(hold_positions or {})
        self._hold_request = hold
        for name, value in hold.items():
            if name not in by_name:
                raise ModelError(f'hold_positions names {name!r}, which is not a movable joint')
            j = by_name[name]
            lo = -np.inf if j.continuous else pin_model.lowerPositionLimit[j.idx_q]
            hi = np.inf if j.continuous else pin_model.upperPositionLimit[j.idx_q]
            if not lo <= float(value) <= hi:
                raise ModelError(f'hold_positions[{name!r}] = {value} is outside the joint '
                                 f'limits [{lo}, {hi}]')
        self.hold_positions = {}
        self._q0 = pin.neutral(pin_model)
        for j in all_joints:
            if j.name in self.joint_names:
                continue
            value = float(hold.get(j.name, 0.0))
            if not j.continuous:
                lo = pin_model.lowerPositionLimit[j.idx_q]
                hi = pin_model.upperPositionLimit[j.idx_q]
                if not lo <= value <= hi:   # the default 0 outside the limits: mid-range
                    value = 0.5 * (lo + hi)
            self.hold_positions[j.name] = value
            self._set_angle(self._q0, j, value)
        self.tip_frame = tip_frame
        if tip_frame is not None and not pin_model.existFrame(tip_frame):
            raise ModelError(f'tip frame {tip_frame!r} is not in the model')

    def _limits(self, name, override, from_model):
        values = np.asarray(from_model, dtype=float) if override is None else \
            np.asarray(override, dtype=float)
        if values.shape != (self.n,):
            raise ModelError(f'{name} has {values.size} entries; the model plans {self.n} '
                             f'joints ({", ".join(self.joint_names)})')
        for jname, v in zip(self.joint_names, values):
            if not (np.isfinite(v) and v > 0):
                raise ModelError(f'{name} of joint {jname!r} is {v}: it must be finite and > 0 '
                                 '(set it in the URDF or with the parameter)')
        return values

    @staticmethod
    def _set_angle(q_pin, joint, value):
        if joint.continuous:
            q_pin[joint.idx_q] = np.cos(value)
            q_pin[joint.idx_q + 1] = np.sin(value)
        else:
            q_pin[joint.idx_q] = value

    # ----------------------------------------------------------------- builders
    @classmethod
    def from_urdf(cls, urdf_xml, **kwargs):
        """Build from a URDF XML string (the ``robot_description`` convention)."""
        try:
            pin_model = pin.buildModelFromXML(urdf_xml)
        except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError
            raise ModelError(f'robot_description could not be parsed as URDF: {exc}') from None
        return cls(pin_model, **kwargs)

    @classmethod
    def from_urdf_file(cls, path, **kwargs):
        """Build from a URDF file."""
        try:
            with open(path, encoding='utf-8') as f:
                xml = f.read()
        except OSError as exc:
            raise ModelError(f'urdf_file {path!r} cannot be read: {exc.strerror}') from None
        return cls.from_urdf(xml, **kwargs)

    @classmethod
    def builtin(cls, **kwargs):
        """Shiller's Table 1 two-link arm (horizontal plane, no gravity torque)."""
        kwargs.setdefault('tip_frame', BUILTIN_TIP_FRAME)
        return cls.from_urdf(BUILTIN_URDF, **kwargs)

    def subset(self, joint_names):
        """The same robot planning only ``joint_names`` (limits carried over)."""
        index = {name: i for i, name in enumerate(self.joint_names)}
        for name in joint_names:
            if name not in index:
                raise ModelError(f'joint {name!r} is not a planned joint of the model '
                                 f'(its joints: {", ".join(self.joint_names)})')
        keep = [i for i, name in enumerate(self.joint_names) if name in set(joint_names)]
        return RobotModel(self._model, joint_names=[self.joint_names[i] for i in keep],
                          hold_positions=self._hold_request, gravity=self.gravity,
                          torque_limits=self.torque_limits[keep],
                          velocity_limits=self.velocity_limits[keep], tip_frame=self.tip_frame)

    # ---------------------------------------------------------------- dynamics
    @property
    def pin_model(self):
        return self._model

    def configuration(self, q):
        """Pinocchio configuration vector (nq,) for planned joint positions q (n,)."""
        q_pin = self._q0.copy()
        for j, value in zip(self._joints, q):
            self._set_angle(q_pin, j, value)
        return q_pin

    def _full(self, x):
        v = np.zeros(self._model.nv)
        v[self._iv] = x
        return v

    def rnea(self, q, qd, qdd):
        """Inverse dynamics: tau (n,) [N m] of the planned joints."""
        tau = pin.rnea(self._model, self._data, self.configuration(q), self._full(qd),
                       self._full(qdd))
        return tau[self._iv].copy()

    def configurations(self, Q):
        """Pinocchio configurations (nq, K), Fortran order, of planned positions Q (K, n)."""
        Q = np.asarray(Q, dtype=float).reshape(-1, self.n)
        out = np.asfortranarray(np.repeat(self._q0[:, None], len(Q), axis=1))
        for i, j in enumerate(self._joints):
            if j.continuous:
                out[j.idx_q] = np.cos(Q[:, i])
                out[j.idx_q + 1] = np.sin(Q[:, i])
            else:
                out[j.idx_q] = Q[:, i]
        return out

    def _full_many(self, X):
        out = np.zeros((self._model.nv, len(X)), order='F')
        out[self._iv] = np.asarray(X, dtype=float).T
        return out

    def rnea_many(self, Q, QD, QDD):
        """
        Inverse dynamics for K states: arrays (K, n) in, (K, n) out (one batched call into
        Pinocchio: rneaInParallel on a pool of one model, one thread).
        """
        if len(Q) == 0:
            return np.empty((0, self.n))
        tau = pin.rneaInParallel(1, self._pool, self.configurations(Q), self._full_many(QD),
                                 self._full_many(QDD))
        tau = np.asarray(tau).reshape(self._model.nv, len(Q))   # nv = 1 comes back 1-D
        return np.ascontiguousarray(tau[self._iv].T)

    def mass_matrix(self, q):
        """Joint-space inertia (n, n) [kg m^2] of the planned joints at q."""
        M = pin.crba(self._model, self._data, self.configuration(q))
        M = np.triu(M) + np.triu(M, 1).T
        return M[np.ix_(self._iv, self._iv)]

    def forward_dynamics(self, q, qd, tau):
        """Joint accelerations (n,) under torques tau (n,); other joints held still."""
        if len(self._iv) == self._model.nv:
            # every joint planned: the articulated-body algorithm, one call
            return pin.aba(self._model, self._data, self.configuration(q), self._full(qd),
                           self._full(tau))[self._iv].copy()
        h = self.rnea(q, qd, np.zeros(self.n))
        return np.linalg.solve(self.mass_matrix(q), tau - h)

    def tip_position(self, q):
        """Cartesian position (3,) [m] of the tip frame at planned positions q."""
        if self.tip_frame is None:
            raise ModelError('this model has no tip frame')
        pin.framesForwardKinematics(self._model, self._data, self.configuration(q))
        return self._data.oMf[self._model.getFrameId(self.tip_frame)].translation.copy()
