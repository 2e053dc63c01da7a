"""Stability-aware force sharing (posturemap.muscles.stable_statics, issue 29 item 2): the least stress that balances a
posture with the body's least stiffness eigenvalue above a margin."""


import numpy as np
import pytest

from posturemap.muscles.hill import SEED002_MUSCLES, MuscleSet
from posturemap.muscles.stable_statics import DEG, REACH_DISTURBANCE_NM, StabilityRequirement
from posturemap.muscles.statics import StaticProblem, StaticsSettings
from posturemap.simulation.stability import stance_stability, support_matrix
from posturemap.simulation.upper_limb import UpperLimbGains
from posturemap.simulation.walker import WalkerSupport


@pytest.fixture(scope="module")
def muscles(human):
    return MuscleSet(human, strength_scale=0.3, names=SEED002_MUSCLES)


def _support(human):
    return lambda z: support_matrix(human, z, UpperLimbGains.paper(), WalkerSupport())[0]


def _problem(human, muscles, **settings):
    return StaticProblem(human, muscles, StaticsSettings(**settings), support=_support(human))


def _unknowns(problem, res):
    a = np.array([res["activations"][n] for n in problem.muscles.names])
    return np.r_[a, np.array(res["wrench_right"] + res["wrench_left"]) / problem.weight]


def _objective(problem, z, x):
    _, H, h, _, _, _ = problem._qp(z)
    return 0.5 * x @ H @ x + h @ x


def _tolerance_for(margin, disturbance=0.0, reserve=1.0):
    return (reserve + disturbance) / margin / DEG


def test_the_requirement_is_its_stated_numbers():
    req = StabilityRequirement()
    assert REACH_DISTURBANCE_NM == pytest.approx(1.0 * 9.80665 * 0.4064)
    assert req.margin == pytest.approx((1.0 + REACH_DISTURBANCE_NM) / np.radians(2.0))
    assert StaticsSettings().force_sharing == "stability_aware"
    with pytest.raises(ValueError, match="force_sharing"):
        StaticsSettings(force_sharing="stiff")


def test_a_margin_below_the_unconstrained_stiffness_changes_nothing(human, human_neutral, muscles):
    z = human_neutral.z
    plain = _problem(human, muscles, force_sharing="unconstrained").solve(z)
    lam0 = plain["stiffness"]["min_eigenvalue_Nm_per_rad"]
    low = _problem(human, muscles, stability_tolerance_deg=_tolerance_for(0.5 * lam0),
                   stability_disturbance_Nm=0.0).solve(z)
    assert low["stiffness"]["iterations"] == 0 and low["meets_stability_margin"]
    assert low["activations"] == plain["activations"]


def test_the_stiffness_is_the_stance_stability_of_the_solution(human, human_neutral, muscles):
    """The statics' eigenvalue is stance_stability's with the solution's activations and reserves in equilibrium."""
    z = human_neutral.z
    res = _problem(human, muscles).solve(z)
    reserves = np.array([res["reserves_Nm"][j] for j in human.joint_names])
    from posturemap.muscles.stiffness import BodyStiffness
    a = np.array([res["activations"][n] for n in muscles.names])
    r = BodyStiffness(human, muscles).result(z, a, support=_support(human)(z), joint_torques=reserves)
    assert r.equilibrium_residual < 1e-6
    assert res["stiffness"]["min_eigenvalue_Nm_per_rad"] == pytest.approx(r.min_eigenvalue, abs=1e-4)
    # without the reserves in the balance (what the simulator sees), stance_stability reports the same muscles' stiffness
    s = stance_stability(human, z, walker=WalkerSupport(), muscles=muscles, activations=a)
    assert s["min_eigenvalue"] == pytest.approx(r.min_eigenvalue, abs=0.5 + 0.1 * abs(r.min_eigenvalue))


def test_a_reachable_margin_is_met_at_least_stress(human, human_neutral, muscles):
    z = human_neutral.z
    plain = _problem(human, muscles, force_sharing="unconstrained").solve(z)
    stiffest = _problem(human, muscles, stability_tolerance_deg=0.01).solve(z)      # unreachable: the stiffest
    lam0 = plain["stiffness"]["min_eigenvalue_Nm_per_rad"]
    lam_max = stiffest["stiffness"]["min_eigenvalue_Nm_per_rad"]
    assert lam_max > lam0 + 0.5 and stiffest["stiffness"]["shortfall_Nm_per_rad"] > 0
    m = 0.5 * (lam0 + lam_max)
    p = _problem(human, muscles, stability_tolerance_deg=_tolerance_for(m), stability_disturbance_Nm=0.0)
    res = p.solve(z)
    assert res["solved"] and res["equilibrium_residual"] < 1e-6 and res["meets_stability_margin"]
    lam = res["stiffness"]["min_eigenvalue_Nm_per_rad"]
    assert m - 0.01 <= lam <= m + 0.05                         # the margin binds: more stiffness costs stress
    # least stress: no cheaper feasible point on the segment from the unconstrained to the stiffest solution
    # (the feasible set is convex: lambda_min is concave in the unknowns)
    x0, x1, x = (_unknowns(p, r) for r in (plain, stiffest, res))
    from posturemap.muscles.stable_statics import StiffnessOfSolution
    stiff = StiffnessOfSolution(p.body.terms(z, _support(human)(z)), p, p._matrices(z))
    lo, hi = 0.0, 1.0
    for _ in range(40):
        t = 0.5 * (lo + hi)
        lo, hi = (t, hi) if np.linalg.eigvalsh(stiff.matrix((1 - t) * x0 + t * x1))[0] < m else (lo, t)
    xt = (1 - hi) * x0 + hi * x1
    assert _objective(p, z, x) <= _objective(p, z, xt) + 1e-6
    assert _objective(p, z, x) > _objective(p, z, x0)
