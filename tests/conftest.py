import numpy as np
import pytest

from posturemap.model.standing import human_model
from posturemap.posture.solver import PostureSolver, neutral_posture


@pytest.fixture(scope="session")
def human():
    return human_model("audu2014")


@pytest.fixture(scope="session")
def human_neutral(human):
    return neutral_posture(human)


@pytest.fixture(scope="session")
def human_solver(human):
    return PostureSolver(human)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="session")
def _trajopt_derivatives_interpreted():
    """The trajectory optimisation's per-node derivatives run in CasADi's interpreter in the tests (compiling the
    Hessian of each physics a test builds takes about a minute); tests/trajopt/test_physics.py compiles one
    explicitly and checks it against the interpreter."""
    from posturemap.trajopt import physics
    physics.AUTO_COMPILE = False
    yield
    physics.AUTO_COMPILE = True
