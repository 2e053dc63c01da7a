"""Why seed 000's one-arm stance keeps its joint tone: no stimulation holds it on the published body."""

import numpy as np

from posturemap.feedback.perturbations import ONE_ARM_TONE, one_arm_stiffness
from posturemap.muscles.passive import PassiveJoints
from posturemap.simulation.walker import WalkerSupport


def test_no_stimulation_holds_the_one_arm_stance_on_the_published_body_the_tone_does(setup):
    """Least stable mode at the quiet posture: negative at the standing minima and lower still with every
    channel at its maximum (the simulator's muscles add no stiffness along it), with or without a one-hand
    torso-pitch support; positive with the tone.  When the muscles gain a stiffness that changes this
    (e.g. short-range stiffness), this test fails and the tone can go."""
    pmax = np.array([c.pw_max_us for c in setup.table.channels])
    tone = one_arm_stiffness(setup, passive=PassiveJoints(model="limit_moments", tone=ONE_ARM_TONE))
    assert tone["stable"] and tone["min_eigenvalue"] > 10.0
    for walker in (None, WalkerSupport(n_arms=1)):
        minima = one_arm_stiffness(setup, walker=walker)
        full = one_arm_stiffness(setup, pmax, walker=walker)
        assert minima["min_eigenvalue"] < -10.0 and full["min_eigenvalue"] < minima["min_eigenvalue"], (minima, full)
        assert "trunk_flexion" in full["worst_mode_joints"]
