import jax
import pytest

from rail_jax import demos, envs


@pytest.fixture(scope="session")
def reacher():
    return envs.make("reacher")


@pytest.fixture(scope="session")
def hopper():
    return envs.make("hopper")


@pytest.fixture(scope="session")
def reacher_demos():
    d, meta = demos.load(demos.shipped_path("reacher"), "reacher")
    return jax.tree.map(lambda x: x[:18], d), meta
