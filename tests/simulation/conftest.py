import numpy as np
import pytest

from posturemap.muscles.hill import SEED002_MUSCLES, MuscleSet
from posturemap.muscles.statics import StaticProblem, StaticsSettings
from posturemap.simulation.simulator import SimulationConfig, Simulator


@pytest.fixture(scope="session")
def muscles(human):
    return MuscleSet(human, 0.3, SEED002_MUSCLES)


@pytest.fixture(scope="session")
def baseline(human, human_neutral, muscles):
    sol = StaticProblem(human, muscles, StaticsSettings(force_sharing="unconstrained")).solve(human_neutral.z)
    return np.clip([sol["activations"][n] for n in muscles.names], 0.0, 1.0)


@pytest.fixture(scope="session")
def sim(human, human_neutral, muscles):
    """A 2-s simulator; tests run copies of it (``sim.copy(...)``) and leave it unchanged."""
    return Simulator(human, muscles, human_neutral.z, SimulationConfig(duration=2.0))
