"""Every symbolic quantity against Pinocchio's numeric algorithm, at many random configurations."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from posturemap.model.standing import example_robot_data_dir, load_robot
from posturemap.model.symbolic import KinematicsFunctions

ROOT = Path(__file__).resolve().parents[2]
N_CONFIGS = 50
TOL = 1e-9


def _models(human):
    talos = load_robot(ROOT / "models" / "robots" / "talos.toml").model
    # example-robot-data's human has RevoluteUnaligned joints: exercises the general axis path
    human_erd = pin.buildModelFromUrdf(str(example_robot_data_dir() / "human_description" / "robots" / "human.urdf"),
                                       pin.JointModelFreeFlyer())
    return {"posturemap": human.model, "talos": talos, "erd_human": human_erd}


def _random_z(kin, rng):
    z = rng.uniform(-1.0, 1.0, kin.nz)
    z[3:6] = rng.uniform(-1.4, 1.4, 3)
    return z


@pytest.fixture(scope="module")
def models(human):
    return _models(human)


@pytest.mark.parametrize("name", ["posturemap", "talos", "erd_human"])
def test_com_and_its_jacobian_match_pinocchio(models, name, rng):
    model = models[name]
    data = model.createData()
    kin = KinematicsFunctions(model)
    assert kin.total_mass == pytest.approx(pin.computeTotalMass(model), rel=1e-14)
    for _ in range(N_CONFIGS):
        z = _random_z(kin, rng)
        q = kin.to_pinocchio(z)
        com = pin.centerOfMass(model, data, q)
        assert np.max(np.abs(np.array(kin.com(z)).ravel() - com)) < TOL
        J_pin = pin.jacobianCenterOfMass(model, data, q)
        J_sym = np.array(kin.com_jacobian(z))
        # dCoM/dz = J(v) * dv/dz, the chain rule through Pinocchio's analytic rpy Jacobian
        assert np.max(np.abs(J_sym - J_pin @ kin.velocity_map(z))) < TOL


@pytest.mark.parametrize("name, frames", [
    ("posturemap", ["sole_r", "sole_l", "shoulder_r", "shoulder_l", "accel_pelvis", "accel_torso", "heel_l"]),
    ("talos", ["right_sole_link", "left_sole_link"]),
    ("erd_human", ["left_foot", "right_foot"]),
])
def test_frame_placements_and_jacobians_match_pinocchio(models, name, frames, rng):
    import casadi as ca
    model = models[name]
    data = model.createData()
    kin = KinematicsFunctions(model)
    funcs = {}
    for f in frames:
        p, R = kin.frame_expr(f)
        funcs[f] = (kin.frame_function(f), ca.Function("J", [kin.z], [ca.jacobian(p, kin.z)]))
    for _ in range(N_CONFIGS // 2):
        z = _random_z(kin, rng)
        q = kin.to_pinocchio(z)
        pin.framesForwardKinematics(model, data, q)
        pin.computeJointJacobians(model, data, q)
        T = kin.velocity_map(z)
        for f, (placement, jac) in funcs.items():
            fid = model.getFrameId(f)
            p, R = placement(z)
            assert np.max(np.abs(np.array(p).ravel() - data.oMf[fid].translation)) < TOL
            assert np.max(np.abs(np.array(R) - data.oMf[fid].rotation)) < TOL
            J = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            assert np.max(np.abs(np.array(jac(z)) - J @ T)) < TOL


def test_quaternion_from_roll_pitch_yaw_is_pinocchios(human, rng):
    """to_pinocchio's half-angle quaternion is the one through pin.rpy.rpyToMatrix, up to its sign, and of that
    sign in standing postures; to_pinocchio_many is to_pinocchio row by row."""
    kin = human.kin
    Z = np.array([_random_z(kin, rng) for _ in range(200)])
    for z in Z:
        q = kin.to_pinocchio(z)[3:7]
        ref = pin.Quaternion(pin.rpy.rpyToMatrix(z[3:6])).coeffs()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-15
        if np.all(np.abs(z[3:6]) < 0.5):
            assert np.abs(q - ref).max() < 1e-15
    assert np.array_equal(kin.to_pinocchio_many(Z), np.array([kin.to_pinocchio(z) for z in Z]))
    with pytest.raises(ValueError, match="entries"):
        kin.to_pinocchio_many(np.zeros((2, 3)))


def test_coordinate_round_trip(human, rng):
    kin = human.kin
    for _ in range(20):
        z = _random_z(kin, rng)
        assert np.allclose(kin.from_pinocchio(kin.to_pinocchio(z)), z, atol=1e-12)
    with pytest.raises(ValueError, match="entries"):
        kin.to_pinocchio(np.zeros(3))
    with pytest.raises(KeyError):
        kin.frame_expr("no_such_frame")


def test_unsupported_joint_is_refused():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(NotImplementedError, match="ball"):
        KinematicsFunctions(model)
