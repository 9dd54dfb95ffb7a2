"""Fixtures the whole suite shares, and one persistent XLA compilation cache for it.

Many tests compile the same small train steps and rollouts: in this process, in pytest-xdist's
other workers (`make test` runs two) and in the CLI subprocesses they start, which inherit the
environment set here. The cache ($JAX_COMPILATION_CACHE_DIR; by default xla-tests/ in
rail_jax's cache directory, beside the sampled demonstrations, and kept between runs like
them) lets each such program compile once. A cached program is the program XLA would compile
again, so no assertion depends on it; XLA keys it by the program, jax's version and the flags.
"""

import os

import jax
import pytest

from rail_jax import demonstrations, envs

# the environment for the subprocesses, jax's config for this process (read before any compile)
_CACHE = {"jax_compilation_cache_dir": ("JAX_COMPILATION_CACHE_DIR",
                                        str(demonstrations.cache_dir() / "xla-tests"), str),
          "jax_persistent_cache_min_compile_time_secs": (
              "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2", float),
          "jax_persistent_cache_min_entry_size_bytes": (
              "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0", int)}
for _name, (_var, _default, _type) in _CACHE.items():
    jax.config.update(_name, _type(os.environ.setdefault(_var, _default)))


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
