"""CasADi expressions of a Pinocchio model's kinematics.

Route chosen for Pinocchio -> CasADi (the PyPI ``pin`` wheel has no
``pinocchio.casadi``): we build the forward kinematics here in Python from the
Pinocchio ``Model`` itself (its joint tree, joint placements, joint types,
frames and inertias) instead of compiling a C++ generator against the two
wheels.  Reasons: nothing to compile at install time (no 3-minute build in CI,
no compiler or header layout to depend on), and the posture NLP needs only
kinematics (centre of mass, frame placements).  Dynamics are *not* re-derived
here: static equilibrium, constrained forward dynamics and every dynamics
quantity come from Pinocchio's numeric algorithms.  Every expression built
here is checked against Pinocchio's numeric algorithm (and its analytic
Jacobians) in ``tests/test_symbolic.py``.

Coordinates.  A floating base is described in the NLP by ``z = [p (3), rpy
(3), joint angles]`` with the base rotation ``R = Rz(yaw) Ry(pitch)
Rx(roll)`` (Pinocchio's ``rpy.rpyToMatrix`` convention), so the NLP has no
unit-quaternion constraint; :meth:`KinematicsFunctions.to_pinocchio` converts
to Pinocchio's ``q``.  Joint angles keep Pinocchio's order.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pinocchio as pin

_SUPPORTED = ("JointModelFreeFlyer", "JointModelRX", "JointModelRY", "JointModelRZ",
              "JointModelRevoluteUnaligned", "JointModelPX", "JointModelPY", "JointModelPZ",
              "JointModelPrismaticUnaligned")


def axis_rotation(axis: np.ndarray, angle) -> ca.SX:
    """Rotation matrix about a unit axis (Rodrigues), as CasADi."""
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = ca.SX(np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]]))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def rpy_to_matrix(rpy) -> ca.SX:
    """R = Rz(yaw) Ry(pitch) Rx(roll), the convention of ``pinocchio.rpy.rpyToMatrix``."""
    return axis_rotation([0, 0, 1], rpy[2]) @ axis_rotation([0, 1, 0], rpy[1]) @ axis_rotation([1, 0, 0], rpy[0])


def joint_axis(joint) -> tuple[str, np.ndarray]:
    name = joint.shortname()
    if name not in _SUPPORTED:
        raise NotImplementedError(
            f"joint type {name} is not supported by posturemap.symbolic (supported: {', '.join(_SUPPORTED)})")
    fixed = {"X": [1.0, 0, 0], "Y": [0, 1.0, 0], "Z": [0, 0, 1.0]}
    if name in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return "revolute", np.array(fixed[name[-1]])
    if name in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return "prismatic", np.array(fixed[name[-1]])
    if name == "JointModelRevoluteUnaligned":
        return "revolute", np.array(joint.extract().axis)
    if name == "JointModelPrismaticUnaligned":
        return "prismatic", np.array(joint.extract().axis)
    return "freeflyer", None


def rpy_quaternion(roll, pitch, yaw, xp=np):
    """The unit quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (``pin.rpy.rpyToMatrix``'s convention)
    from the half angles, q = q_z q_y q_x: Pinocchio's conversion (through the matrix) up to the quaternion's sign
    (the same sign in standing postures; tested).  ``xp``: :mod:`math` for floats, :mod:`numpy` for arrays."""
    cr, sr = xp.cos(0.5 * roll), xp.sin(0.5 * roll)
    cp, sp = xp.cos(0.5 * pitch), xp.sin(0.5 * pitch)
    cy, sy = xp.cos(0.5 * yaw), xp.sin(0.5 * yaw)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


class KinematicsFunctions:
    """Symbolic forward kinematics of a Pinocchio model.

    ``floating`` is True when joint 1 is a free flyer.  ``nz`` is the size of
    the NLP coordinate vector ``z``; ``joint_slice`` selects the joint angles
    within ``z``.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.floating = model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer"
        for j in range(2 if self.floating else 1, model.njoints):
            if model.joints[j].nq != 1:
                raise NotImplementedError(
                    f"joint {model.names[j]} ({model.joints[j].shortname()}) has {model.joints[j].nq} coordinates; "
                    "only a root free flyer and one-coordinate joints are supported")
        self.n_base = 6 if self.floating else 0
        self.nz = self.n_base + (model.nq - 7 if self.floating else model.nq)
        self.joint_slice = slice(self.n_base, self.nz)
        self.z = ca.SX.sym("z", self.nz)
        self._placements = self._forward_kinematics(self.z)
        self.total_mass = float(sum(model.inertias[j].mass for j in range(1, model.njoints)))
        com = ca.SX.zeros(3)
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            R, p = self._placements[j]
            com += inertia.mass * (p + R @ ca.SX(np.asarray(inertia.lever)))
        self.com_expr = com / self.total_mass
        self.com = ca.Function("com", [self.z], [self.com_expr], ["z"], ["com"])
        self.com_jacobian = ca.Function("com_jacobian", [self.z], [ca.jacobian(self.com_expr, self.z)])

    def joint_value(self, z, j):
        # index of joint j's coordinate inside z
        offset = self.model.joints[j].idx_q - (7 - self.n_base if self.floating else 0)
        return z[offset]

    def _forward_kinematics(self, z):
        model = self.model
        placements = [(ca.SX.eye(3), ca.SX.zeros(3))]
        for j in range(1, model.njoints):
            parent_R, parent_p = placements[model.parents[j]]
            M = model.jointPlacements[j]
            R = parent_R @ ca.SX(M.rotation)
            p = parent_p + parent_R @ ca.SX(M.translation)
            kind, axis = joint_axis(model.joints[j])
            if kind == "freeflyer":
                p = p + R @ z[0:3]
                R = R @ rpy_to_matrix(z[3:6])
            elif kind == "revolute":
                R = R @ axis_rotation(axis, self.joint_value(z, j))
            else:
                p = p + R @ (ca.SX(axis / np.linalg.norm(axis)) * self.joint_value(z, j))
            placements.append((R, p))
        return placements

    def frame_expr(self, name: str):
        """(position (3), rotation (3x3)) of a frame as CasADi expressions of ``z``."""
        if not self.model.existFrame(name):
            raise KeyError(f"frame {name!r} is not in model {self.model.name!r}")
        frame = self.model.frames[self.model.getFrameId(name)]
        R, p = self._placements[frame.parentJoint]
        return p + R @ ca.SX(frame.placement.translation), R @ ca.SX(frame.placement.rotation)

    def point_expr(self, frame: str, local_point) -> ca.SX:
        """World position (CasADi, function of ``z``) of a point fixed in a frame (link names are frames)."""
        p, R = self.frame_expr(frame)
        return p + R @ ca.SX(np.asarray(local_point, dtype=float).reshape(3))

    def frame_function(self, name: str) -> ca.Function:
        p, R = self.frame_expr(name)
        return ca.Function(f"placement_{name}", [self.z], [p, R], ["z"], ["position", "rotation"])

    # --- conversions between z and Pinocchio's q --------------------------------------------
    def to_pinocchio(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=float).ravel()
        if z.size != self.nz:
            raise ValueError(f"z has {z.size} entries, the model needs {self.nz}")
        if not self.floating:
            return z.copy()
        q = np.empty(self.nz + 1)
        q[0:3] = z[0:3]
        q[3:7] = rpy_quaternion(z[3], z[4], z[5], math)      # math: a third of Pinocchio's conversion's cost
        q[7:] = z[6:]
        return q

    def to_pinocchio_many(self, Z) -> np.ndarray:
        """:meth:`to_pinocchio` of every row of ``Z`` (n, nz): (n, nq), vectorised."""
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        if Z.shape[1] != self.nz:
            raise ValueError(f"z has {Z.shape[1]} entries, the model needs {self.nz}")
        if not self.floating:
            return Z.copy()
        return np.hstack([Z[:, 0:3], np.stack(rpy_quaternion(Z[:, 3], Z[:, 4], Z[:, 5], np), axis=1), Z[:, 6:]])

    def from_pinocchio(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).ravel()
        if not self.floating:
            return q.copy()
        quat = pin.Quaternion(q[6], q[3], q[4], q[5])
        quat.normalize()
        return np.concatenate([q[0:3], pin.rpy.matrixToRpy(quat.toRotationMatrix()), q[7:]])

    def velocity_map(self, z) -> np.ndarray:
        """Matrix T with v = T dz/dt (Pinocchio's tangent velocity from NLP-coordinate rates).

        The free-flyer's linear velocity is expressed in the base frame,
        its angular velocity too (``pin.rpy.computeRpyJacobian`` in LOCAL).
        """
        z = np.asarray(z, dtype=float).ravel()
        T = np.eye(self.nz)
        if self.floating:
            R = pin.rpy.rpyToMatrix(z[3:6])
            T[0:3, 0:3] = R.T
            T[3:6, 3:6] = pin.rpy.computeRpyJacobian(z[3:6], pin.ReferenceFrame.LOCAL)
        return T
