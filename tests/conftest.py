"""Fixtures the whole suite shares, and one persistent XLA compilation cache for it.

Many tests compile the same small train steps and rollouts: in this process, in pytest-xdist's
other workers (`make test` runs two) and in the CLI subprocesses they start, which inherit the
environment set here. The cache ($JAX_COMPILATION_CACHE_DIR; by default .jax-cache/ in the
repository, kept between runs) lets each such program compile once. A cached program is the
program XLA would compile again, so no assertion depends on it.
"""

import os
from pathlib import Path

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).parents[1] / ".jax-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax
import pytest

from rail_jax import demonstrations, envs


@pytest.fixture(scope="session")
def reacher():
    return envs.make("reacher")


@pytest.fixture(scope="session")
def hopper():
    return envs.make("hopper")


@pytest.fixture(scope="session")
def reacher_demos():
    d, meta = demonstrations.load(demonstrations.shipped_path("reacher"), "reacher")
    return jax.tree.map(lambda x: x[:18], d), meta
