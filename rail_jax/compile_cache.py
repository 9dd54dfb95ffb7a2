"""jax's persistent compilation cache, for every command.

A train step with MJX physics in it takes a while to compile (about a minute for Humanoid on a
GPU, 20–30 s for Reacher on a 2-core CPU). With the cache, the second command of the same
settings on a machine (a resumed run, a continued sweep, another seed, an evaluation of the
same task) loads the compiled program instead. XLA keys an entry by the program, jax's
version, the device and the flags, so a loaded program is the one XLA would compile again.
"""

from __future__ import annotations

import importlib.util

import jax

from rail_jax.demonstrations import cache_dir

MAX_BYTES = 4 << 30  # beyond it jax drops the least recently used entries


def enable() -> None:
    """Caches compiled programs in `xla/` under rail_jax's cache directory ($RAIL_JAX_CACHE,
    else ~/.cache/rail_jax, beside the sampled demonstrations). A cache directory already set
    ($JAX_COMPILATION_CACHE_DIR, or jax's config) is kept, and JAX_ENABLE_COMPILATION_CACHE=false
    turns caching off. Call before the first compile: jax decides once per process. Entries
    past MAX_BYTES go, least recently used first."""
    if jax.config.jax_compilation_cache_dir:
        return
    jax.config.update("jax_compilation_cache_dir", str(cache_dir() / "xla"))
    # jax's default is no bound; its eviction takes a file lock from the filelock package (a
    # dependency here), without which every cache read fails, so a machine without it stays
    # unbounded
    if jax.config.jax_compilation_cache_max_size < 0 and importlib.util.find_spec("filelock"):
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
