"""Static inverse dynamics with force sharing: equilibrium, physical wrenches, QP vs IPOPT."""

import numpy as np
import pinocchio as pin
import pytest

from posturemap.muscles.hill import SEED002_MUSCLES, MuscleSet
from posturemap.muscles.statics import StaticProblem, StaticsSettings, solve_statics_ipopt

PLAIN = StaticsSettings(force_sharing="unconstrained")    # seed 002's Eq. 4-5 (tests/muscles/test_stable_statics.py: the rest)


@pytest.fixture(scope="module")
def muscles(human):
    return MuscleSet(human, strength_scale=0.3, names=SEED002_MUSCLES)


@pytest.fixture(scope="module")
def problem(human, muscles):
    return StaticProblem(human, muscles, PLAIN)


@pytest.fixture(scope="module")
def postures(human, human_neutral, human_solver):
    offsets = [(0.0, 0.0), (0.04, 0.02), (0.10, -0.06), (0.16, 0.08), (0.02, 0.10)]
    return [human_solver.solve(human_neutral.com[:2] + o, human_neutral.z).z for o in offsets]


def test_full_closed_chain_equilibrium(human, problem, postures, muscles):
    for z in postures:
        res = problem.solve(z)
        # OSQP, or IPOPT reported as such where ADMM stalls (a bounded solve far forward: 28 N m at strength 0.3)
        assert res["solved"] and (res["status"] == "solved" or res["solver"] == "ipopt (osqp: maximum iterations reached)")
        assert res["equilibrium_residual"] <= 1e-6
        # rebuild the balance independently from the reported quantities
        q = human.q_from_z(z)
        data = human.model.createData()
        g = pin.computeGeneralizedGravity(human.model, data, q)
        pin.computeJointJacobians(human.model, data, q)
        pin.updateFramePlacements(human.model, data)
        tau = np.zeros(human.model.nv)
        for frame, key in zip(human.stance.sole_frames, ("wrench_right", "wrench_left")):
            J = pin.getFrameJacobian(human.model, data, human.model.getFrameId(frame), pin.ReferenceFrame.LOCAL)
            tau += J.T @ np.array(res[key])
        a = np.array([res["activations"][n] for n in muscles.names])
        tau += muscles.generalized_forces(a, z)
        tau[6:] += np.array([res["reserves_Nm"][n] for n in human.joint_names])
        tau[6:] += problem.passive.moments(human.joint_names, z[6:])       # the body's passive joint moments
        assert np.max(np.abs(tau - g)) < 1e-6


def test_wrenches_are_physically_possible(human, problem, postures):
    xb, xf, hw = human.stance.sole_rect
    mu = problem.settings.friction
    for z in postures:
        res = problem.solve(z)
        for key, cop in (("wrench_right", "cop_right_m"), ("wrench_left", "cop_left_m")):
            fx, fy, fz, mx, my, mz = res[key]
            assert fz >= -1e-6
            if fz > 1.0:
                assert xb - 1e-6 <= res[cop][0] <= xf + 1e-6 and -hw - 1e-6 <= res[cop][1] <= hw + 1e-6
                assert abs(fx) <= mu * fz + 1e-6 and abs(fy) <= mu * fz + 1e-6
        # the feet carry the body weight
        total = res["wrench_right"][2] + res["wrench_left"][2]
        assert total == pytest.approx(human.total_mass * 9.81, rel=0.01)


def test_qp_matches_ipopt_on_the_square_root_objective(problem, postures):
    for z in postures:
        qp = problem.solve(z)
        ref = solve_statics_ipopt(problem, z, qp["reserve_bound_Nm"])     # the same problem (bounded or not)
        assert ref["equilibrium_residual"] < 1e-6
        worst = max(abs(qp["activations"][n] - ref["activations"][n]) for n in qp["activations"])
        # the stress and the reserves' penalty trade along a flat valley: at (0.10, -0.06) the whole objectives agree
        # to 2e-10, the stress part to 3e-6
        assert qp["stress_norm_Pa"] == pytest.approx(ref["stress_norm_Pa"], rel=1e-5)
        assert worst < 1e-3     # the optimum is flat in some directions: activations agree less than the objective


def test_mirror_postures_mirror_activations(human, problem, human_neutral, human_solver):
    za = human_solver.solve(human_neutral.com[:2] + [0.06, 0.05], human_neutral.z).z
    zb = human_solver.solve(human_neutral.com[:2] + [0.06, -0.05], human.mirror_z(za)).z
    ra, rb = problem.solve(za), problem.solve(zb)
    for n, v in ra["activations"].items():
        other = n[:-1] + ("l" if n.endswith("r") else "r")
        assert v == pytest.approx(rb["activations"][other], abs=1e-5)


def test_posture_beyond_the_toes_is_not_hidden(human, problem, human_neutral, human_solver):
    z = human_solver.solve(human_neutral.com[:2] + [0.24, 0.0], human_neutral.z).z   # CoM ahead of the toes
    res = problem.solve(z)
    assert not res["solved"] and not res["holdable"]


def test_reserves_flag_what_the_muscles_cannot_hold(human, muscles, postures):
    weak = StaticProblem(human, MuscleSet(human, strength_scale=0.05, names=SEED002_MUSCLES), PLAIN)
    res = weak.solve(postures[3])
    assert res["solved"] and not res["holdable"] and res["needs_reserve"]
    assert res["activations_at_bounds"]


def test_bad_settings():
    with pytest.raises(ValueError, match="friction"):
        StaticsSettings(friction=0)


# --- co-activation: channels drive several muscles ------------------------------------------------------

@pytest.fixture(scope="module")
def channel_setup(human):
    from posturemap.muscles.activation_map import seed002_coupling, seed002_muscles
    muscles = seed002_muscles(human)
    coupling = seed002_coupling(human)
    return muscles, coupling, StaticProblem(human, muscles, PLAIN, channels=coupling)


def test_coactivated_muscles_move_with_their_channel(human, channel_setup, postures):
    muscles, coupling, problem = channel_setup
    S = coupling.activation_matrix(muscles.names)
    assert problem.na == len(coupling.names) == 18 and problem.nm == 24
    for z in postures[:3]:
        res = problem.solve(z)
        assert res["solved"] and res["equilibrium_residual"] <= 1e-6
        c = np.array([res["channel_activations"][n] for n in coupling.names])
        a = np.array([res["activations"][n] for n in muscles.names])
        np.testing.assert_allclose(a, np.minimum(1.0, S @ c), atol=1e-7)
        assert res["activations"]["latgas_r"] == pytest.approx(res["activations"]["medgas_r"], abs=1e-7)
        assert res["activations"]["perlong_l"] == pytest.approx(res["activations"]["medgas_l"], abs=1e-7)
        assert res["activations"]["pertert_r"] == pytest.approx(res["activations"]["tibant_r"], abs=1e-7)
        assert res["holdable"] <= res["holdable_lower_limb"]
        ref = solve_statics_ipopt(problem, z)
        assert ref["solved"] and ref["stress_norm_Pa"] == pytest.approx(res["stress_norm_Pa"], rel=1e-5)


def test_coupling_cannot_beat_independent_muscles(human, channel_setup, postures):
    muscles, coupling, problem = channel_setup
    free = StaticProblem(human, muscles, PLAIN)
    w = problem.settings.reserve_weight

    def cost(r):      # the QP objective without its tiny wrench term: stress (MPa)^2 + reserve penalty
        return (r["stress_norm_Pa"] / 1e6) ** 2 + w * sum(v * v for v in r["reserves_Nm"].values())

    for z in postures:
        a, b = problem.solve(z), free.solve(z)
        # the coupled problem is the free one restricted to a = S c: its optimum is never lower
        assert cost(a) >= cost(b) - 1e-4


def test_one_channel_per_muscle_is_the_free_problem(human, muscles, problem, postures):
    from posturemap.muscles.activation_map import ChannelCoupling
    own = ChannelCoupling(tuple((f"C{n}", ((n, 1.0),)) for n in muscles.names))
    res, ref = StaticProblem(human, muscles, PLAIN, channels=own).solve(postures[1]), problem.solve(postures[1])
    for n in muscles.names:
        assert res["activations"][n] == pytest.approx(ref["activations"][n], abs=1e-6)


def test_shares_above_one_are_capped(human, muscles, postures):
    from posturemap.muscles.activation_map import ChannelCoupling
    # two channels on medgas_r: 0.8 + 0.8 > 1, so S c <= 1 must bind the sum
    chans = [(f"C{n}", ((n, 1.0),)) for n in muscles.names if n != "medgas_r"]
    chans += [("A", (("medgas_r", 0.8),)), ("B", (("medgas_r", 0.8),))]
    p = StaticProblem(human, muscles, PLAIN, channels=ChannelCoupling(tuple(chans)))
    res = p.solve(postures[3])
    assert res["solved"]
    c = res["channel_activations"]
    assert 0.8 * (c["A"] + c["B"]) <= 1 + 1e-6
    assert res["activations"]["medgas_r"] == pytest.approx(min(1.0, 0.8 * (c["A"] + c["B"])), abs=1e-6)


def test_channels_driving_none_of_the_muscles_are_refused(human, muscles):
    from posturemap.muscles.activation_map import ChannelCoupling
    with pytest.raises(ValueError, match="no channel"):
        StaticProblem(human, muscles, PLAIN, channels=ChannelCoupling((("X", (("soleus_r", 1.0),)),)))


def test_the_least_largest_reserve_bounds_what_any_activation_needs(human, muscles, postures):
    """The LP's bound is never above the QP's largest lower-limb reserve, its reserves are what it says, zero where
    the muscles hold the posture, and it flags what weak muscles cannot hold whatever their activations."""
    from posturemap.muscles.statics import UPPER_LIMB_CARRIED
    legs = [j for j in human.joint_names if j not in UPPER_LIMB_CARRIED]
    for strength, z in ((0.3, postures[0]), (0.05, postures[3])):
        pb = StaticProblem(human, MuscleSet(human, strength_scale=strength, names=SEED002_MUSCLES), PLAIN)
        qp, lp = pb.solve(z), pb.least_largest_reserve(z)
        assert lp["solved"] and lp["joints"] == legs
        qp_largest = max(abs(qp["reserves_Nm"][j]) for j in legs)
        assert lp["bound_Nm"] <= qp_largest + 1e-6
        assert max(abs(v) for v in lp["reserves_Nm"].values()) <= lp["bound_Nm"] + 1e-6
    assert pb.least_largest_reserve(z)["bound_Nm"] > pb.settings.reserve_threshold      # strength 0.05, far forward
    held = StaticProblem(human, MuscleSet(human, strength_scale=0.5, names=SEED002_MUSCLES), PLAIN).least_largest_reserve(
        postures[0])                                   # neutral: at 0.3 the 16 muscles leave 0.5 N m at every leg joint
    assert held["holdable"] and held["bound_Nm"] < 1e-6
    with pytest.raises(ValueError, match="unknown"):
        StaticProblem(human, muscles, PLAIN).least_largest_reserve(postures[0], joints=["elbow"])


def test_eq5_as_constraints_only_where_the_penalty_leaves_a_leg_reserve(human, muscles, postures):
    """``lower_limb_reserves="least_largest"`` (the default) changes nothing where the penalty holds the posture;
    elsewhere every lower-limb reserve is within max(threshold - margin, t* + margin), t* the LP's bound."""
    from posturemap.muscles.statics import RESERVE_BOUND_MARGIN, UPPER_LIMB_CARRIED
    legs = [j for j in human.joint_names if j not in UPPER_LIMB_CARRIED]
    penalty = StaticProblem(human, muscles, StaticsSettings(lower_limb_reserves="penalty", force_sharing="unconstrained"))
    bounded = StaticProblem(human, muscles, PLAIN)
    seen = set()
    for z in postures:
        p, b = penalty.solve(z), bounded.solve(z)
        assert p["reserve_bound_Nm"] is None
        if p["holdable_lower_limb"]:
            assert b["reserve_bound_Nm"] is None and b["activations"] == p["activations"]
            seen.add("held")
            continue
        t = bounded.least_largest_reserve(z)["bound_Nm"]
        bound = max(1.0 - RESERVE_BOUND_MARGIN, t + RESERVE_BOUND_MARGIN)
        assert b["solved"] and b["reserve_bound_Nm"] == pytest.approx(bound)
        assert b["least_largest_reserve_Nm"] == pytest.approx(t)
        assert max(abs(b["reserves_Nm"][j]) for j in legs) <= bound + 1e-6
        assert b["holdable_lower_limb"] == (bound < 1.0)
        assert b["equilibrium_residual"] <= 1e-6
        # the same bounded problem by IPOPT (Eq. 4's square root) finds the same activations
        ref = solve_statics_ipopt(bounded, z, bound)
        assert ref["solved"]
        for n in muscles.names:
            assert ref["activations"][n] == pytest.approx(b["activations"][n], abs=1e-4)
        seen.add("bounded")
    assert seen == {"held", "bounded"}


def test_a_posture_the_penalty_drops_is_held_with_its_reserves_bounded(human, muscles, postures):
    """A penalty too light to keep the legs' reserves small (1e-3 per (N m)^2, the minimum the configuration
    allows) leaves 1.3 N m at neutral, where the muscles can hold the legs (the LP's bound is 0): the bound does."""
    light = dict(reserve_weight=1e-3, force_sharing="unconstrained")
    p = StaticProblem(human, muscles, StaticsSettings(lower_limb_reserves="penalty", **light)).solve(postures[0])
    b = StaticProblem(human, muscles, StaticsSettings(**light)).solve(postures[0])
    assert p["solved"] and not p["holdable_lower_limb"]
    assert b["solved"] and b["holdable_lower_limb"] and b["least_largest_reserve_Nm"] < 1e-6
    assert b["penalty_solution"]["needs_reserve"] == p["needs_reserve"]
    assert b["penalty_solution"]["max_lower_limb_reserve_Nm"] > 1.0


def test_unknown_reserve_modes_are_refused():
    with pytest.raises(ValueError, match="lower_limb_reserves"):
        StaticsSettings(lower_limb_reserves="free")
