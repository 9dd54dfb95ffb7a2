"""The persistent compilation cache the commands turn on: where it goes, what keeps it off."""

import os
import subprocess
import sys

import pytest

from rail_jax import compile_cache

COMPILE = """
import jax, jax.numpy as jnp
from rail_jax import compile_cache
hits = []
jax.monitoring.register_event_listener(
    lambda event, **kw: hits.append(1) if event == "/jax/compilation_cache/cache_hits" else None)
compile_cache.enable()
jax.jit(lambda x: jnp.sin(x) * 2 + 1)(jnp.ones(3)).block_until_ready()
print(jax.config.jax_compilation_cache_dir, jax.config.jax_compilation_cache_max_size, len(hits))
"""


def _compile(tmp_path, **env):
    base = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    # the suite's own cache settings would keep this program's entry out; these let it in
    base.update(RAIL_JAX_CACHE=str(tmp_path / "cache"), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0", **env)
    p = subprocess.run([sys.executable, "-c", COMPILE], env=base, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    return p.stdout.split()


def _entries(d):
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


def test_programs_are_cached_under_rail_jax_s_cache_directory_and_loaded_again(tmp_path):
    where, bound, hits = _compile(tmp_path)
    assert where == str(tmp_path / "cache" / "xla") and int(bound) == compile_cache.MAX_BYTES
    assert int(hits) == 0 and any(e.endswith("-cache") for e in _entries(tmp_path / "cache" / "xla"))
    # the same programs in a new process: loaded from the cache, every one
    assert int(_compile(tmp_path)[2]) >= 1


def test_a_cache_directory_set_already_is_kept_and_caching_can_be_turned_off(tmp_path):
    where, _, _ = _compile(tmp_path, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "mine"))
    assert where == str(tmp_path / "mine") and _entries(tmp_path / "mine")
    assert not (tmp_path / "cache" / "xla").exists()
    assert _compile(tmp_path, JAX_ENABLE_COMPILATION_CACHE="false")[2] == "0"
    assert not _entries(tmp_path / "cache" / "xla")


@pytest.mark.parametrize("command", ["train", "sweep", "evaluate", "expert", "demos"])
def test_every_compiling_command_turns_the_cache_on_first(command, monkeypatch, capsys):
    import importlib

    calls = []
    monkeypatch.setattr(compile_cache, "enable", lambda: calls.append(command))
    assert importlib.import_module(f"rail_jax.{command}").main(["no_such_key=1"]) == 2
    assert calls == [command]
