"""Expert demonstrations: strict .npz I/O in openai/imitation's layout, the shipped experts'
demonstrations, and sampling them from an expert (`python -m rail_jax.demos` is the command).

Layout: obs_B_T_Do, a_B_T_Da, r_B_T, len_B (right-padded with zeros), plus `meta`, a JSON
string (env, sizes, episode length, expert return mean and std, seed, mode, version).

A shipped expert (rail_jax/experts/NAME/) holds its demonstrations as demos.npz, or, where
they would be too large for the repository, a recipe demos.json ({"n", "seed", "mode"}) from
which they are sampled on first use into a cache outside the repository ($RAIL_JAX_CACHE, else
$XDG_CACHE_HOME/rail_jax, else ~/.cache/rail_jax), keyed by the recipe and the expert's
checkpoint, so a new expert or recipe never reads a stale file.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import rail_jax
from rail_jax import envs, learner, policies
from rail_jax.options import ConfigError

KEYS = ("obs_B_T_Do", "a_B_T_Da", "r_B_T", "len_B")
SHIPPED = Path(__file__).resolve().parent / "experts"  # package data: an installed wheel has it


class DemoError(ValueError):
    """A demonstration file that cannot be used; str() names the file and the problem."""


def for_config(cfg):
    """The first cfg.expert_trajectories demonstrations of cfg.expert (or the shipped ones);
    ConfigError naming the key on a file that cannot be used."""
    try:
        path = Path(cfg.expert) if cfg.expert else shipped_path(cfg.env)
        if cfg.expert is None and not path.is_file():
            raise ConfigError(
                f"expert: no demonstrations shipped for {cfg.env}; pass expert=PATH (make one "
                f"with python -m rail_jax.expert env={cfg.env}, then python -m rail_jax.demos "
                f"env={cfg.env} expert=runs/expert-{cfg.env} out=PATH)")
        d, _ = load(path, cfg.env)
    except DemoError as e:
        raise ConfigError(f"expert: {e}") from None
    if d.obs.shape[0] < cfg.expert_trajectories:
        raise ConfigError(f"expert_trajectories: {path} holds only {d.obs.shape[0]} "
                          f"trajectories, {cfg.expert_trajectories} asked for")
    return jax.tree.map(lambda x: x[: cfg.expert_trajectories], d)


def cache_dir() -> Path:
    if os.environ.get("RAIL_JAX_CACHE"):
        return Path(os.environ["RAIL_JAX_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rail_jax"


def shipped_path(env_name: str) -> Path:
    """The shipped demonstrations of `env_name`: the expert's demos.npz, or the cached file its
    recipe regenerates (sampled now if not cached yet)."""
    expert_dir = SHIPPED / env_name
    if (expert_dir / "demos.npz").is_file() or not (expert_dir / "demos.json").is_file():
        return expert_dir / "demos.npz"
    return regenerate(expert_dir)


def _fingerprint(expert_dir: Path, recipe: dict) -> str:
    """Hash of the recipe and of every file of the expert's last checkpoint."""
    h = hashlib.sha256(json.dumps(recipe, sort_keys=True).encode())
    last = sorted(p for p in (expert_dir / "checkpoints").glob("*") if p.is_dir())[-1:]
    for f in sorted(p for d in last for p in d.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(expert_dir)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def regenerate(expert_dir: str | Path) -> Path:
    """The cached demonstrations of expert_dir's demos.json recipe, sampled if missing."""
    expert_dir = Path(expert_dir)
    try:
        recipe = json.loads((expert_dir / "demos.json").read_text())
        n, seed, mode = int(recipe["n"]), int(recipe["seed"]), recipe["mode"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DemoError(f"{expert_dir / 'demos.json'}: not a recipe with n, seed and mode "
                        f"({type(e).__name__}: {e})") from None
    agent = policies.load(expert_dir)
    path = cache_dir() / "demos" / f"{agent.env_name}-{_fingerprint(expert_dir, recipe)}.npz"
    if not path.is_file():
        print(f"sampling {n} demonstrations from {expert_dir} into {path} (once)", flush=True)
        write(agent, n, seed, mode, path, str(expert_dir))  # whole or absent, also in a race
    return path


def write(agent, n: int, seed: int, mode: str, out: str | Path, expert: str) -> np.ndarray:
    """Samples n full-length episodes of `agent` with PRNGKey(seed) and saves them to `out` with
    their metadata; returns the episodes' true returns."""
    if mode not in ("stochastic", "mean"):
        raise ConfigError(f"mode: must be stochastic or mean, not {mode!r}")
    obs, act, rew, length = policies.sample(agent, n, jax.random.PRNGKey(seed), mode == "mean")
    returns = rew.sum(1)
    env = agent.env
    meta = dict(env=agent.env_name, obs_size=envs.observation_size(env), act_size=env.action_size,
                episode_length=envs.task(agent.env_name).episode_length,
                expert_return_mean=float(returns.mean()), expert_return_std=float(returns.std()),
                seed=seed, mode=mode, expert=expert, version=rail_jax.__version__)
    save(out, obs, act, rew, length, meta)
    return returns


def save(path: str | Path, obs, act, rew, length, meta: dict) -> None:
    """Whole or not at all: written beside `path`, then renamed over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:  # a file object keeps numpy from appending ".npz"
            np.savez_compressed(f, obs_B_T_Do=np.asarray(obs, np.float32),
                                a_B_T_Da=np.asarray(act, np.float32),
                                r_B_T=np.asarray(rew, np.float32),
                                len_B=np.asarray(length, np.int32), meta=np.array(json.dumps(meta)))
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def digest(path: str | Path) -> str:
    """SHA-256 of the arrays alone (name, dtype, shape, bytes in KEYS order).

    The file's own SHA-256 also covers its metadata, whose `expert` path is absolute, so one
    recipe sampled into two checkouts at different paths gives different files even when
    every sampled number agrees; this says whether the numbers do."""
    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as f:
        for k in KEYS:
            x = np.ascontiguousarray(f[k])
            h.update(f"{k} {x.dtype.str} {x.shape}\n".encode())
            h.update(x.tobytes())
    return h.hexdigest()


def load(path: str | Path, env_name: str | None = None):
    """Reads and checks a demonstration file; returns (learner.Demos, meta).

    Raises DemoError for a missing, truncated or non-npz file, a missing key, inconsistent
    shapes or lengths, NaN/inf, or sizes that do not match `env_name`'s observation/action.
    """
    path = Path(path)

    def fail(problem):
        raise DemoError(f"{path}: {problem}")

    if not path.is_file():
        fail("no such file")
    try:
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in KEYS if k not in f.files]
            if missing:
                fail(f"missing key(s) {', '.join(missing)}")
            arrays = {k: f[k] for k in KEYS}
            meta = json.loads(str(f["meta"])) if "meta" in f.files else {}
    except DemoError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, json.JSONDecodeError) as e:
        fail(f"not a readable .npz file ({type(e).__name__}: {e})")
    obs, act, rew, length = (arrays[k] for k in KEYS)
    if obs.ndim != 3 or act.ndim != 3 or rew.ndim != 2 or length.ndim != 1:
        fail(f"expected ranks 3, 3, 2, 1 for {', '.join(KEYS)}; got "
             f"{obs.ndim}, {act.ndim}, {rew.ndim}, {length.ndim}")
    b, t = obs.shape[:2]
    if act.shape[:2] != (b, t) or rew.shape != (b, t) or length.shape != (b,):
        fail(f"inconsistent shapes: obs {obs.shape}, actions {act.shape}, rewards {rew.shape}, "
             f"lengths {length.shape}")
    if b == 0:
        fail("holds no trajectories")
    if not np.issubdtype(length.dtype, np.integer) or length.min() < 1 or length.max() > t:
        fail(f"lengths must be integers in [1, {t}]")
    for k, x in (("obs_B_T_Do", obs), ("a_B_T_Da", act), ("r_B_T", rew)):
        if not np.all(np.isfinite(x)):
            fail(f"{k} holds NaN or inf")
    if env_name is not None:
        env = envs.make(env_name)
        if obs.shape[2] != envs.observation_size(env) or act.shape[2] != env.action_size:
            fail(f"observation/action sizes {obs.shape[2]}/{act.shape[2]} do not match {env_name}'s "
                 f"{envs.observation_size(env)}/{env.action_size}")
    demos = learner.Demos(jnp.asarray(obs), jnp.asarray(act), jnp.asarray(length, jnp.int32))
    return demos, meta
