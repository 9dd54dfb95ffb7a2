"""Experts on the true reward: brax's PPO trainer with its published settings (rail_jax.ppo).

    python -m rail_jax.expert env=NAME [seed=0] [out=runs/expert-NAME] [num_timesteps=N]
        [num_envs=B] [num_evals=K] [max_seconds=S]

Training evaluates K times; each evaluation writes a checkpoint in brax's format
(out/checkpoints/STEP/, STEP counting every command's steps) and a line of out/metrics.jsonl.
`max_seconds` ends a command at the first checkpoint past it. The same command again resumes
from the last checkpoint's parameters (policy, value, normalizer; PPO's optimizer state starts
afresh, as brax restores it) and trains what is left of num_timesteps, so a long training spans
several commands. out/expert.json holds the settings, the steps and seconds done, and one
segment per command (its card, commit, date, command, and the steps it trained).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

from rail_jax import compile_cache, envs, ppo, provenance
from rail_jax.options import ConfigError, above, at_least, help_text, option, parse, wants_help
from rail_jax.rundir import EXIT_SIGNAL, Signals, exit_code, write_atomic


class _Stop(Exception):
    pass


def _checkpoints(out: Path) -> list[Path]:
    return sorted((out / "checkpoints").glob("[0-9]" * 12))


def resume_step(meta: dict, checkpoints: list[Path]) -> int:
    """The env step training resumes from: the last checkpoint's. brax saves a checkpoint before
    it evaluates, so a command killed in that evaluation leaves expert.json a checkpoint behind."""
    return max([meta["env_steps"]] + [int(c.name) for c in checkpoints])


def train(env_name: str, out: str | Path, seed: int = 0, max_seconds: float | None = None,
          num_evals: int = 20, command: str = "rail_jax.expert.train", stop=lambda: False,
          **overrides) -> dict:
    """Trains (or resumes) an expert in `out`; returns expert.json's contents. Ends at the
    first checkpoint past `max_seconds`, or where `stop()` is true."""
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import networks as ppo_networks

    out = Path(out).absolute()  # orbax refuses relative checkpoint paths
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "expert.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {
        "trainer": "brax_ppo", "env": env_name, "seed": seed,
        "settings": ppo.settings(env_name, **overrides), "env_steps": 0, "seconds": 0.0}
    if meta["env"] != env_name:
        raise ConfigError(f"out: {out} holds an expert for {meta['env']}, not {env_name}")
    s, last = meta["settings"], _checkpoints(out)
    done = meta["env_steps"] = resume_step(meta, last)
    left = s["num_timesteps"] - done
    if left <= 0:
        return meta
    env = envs.make(env_name)
    config = ppo_checkpoint.network_config(observation_size=envs.observation_size(env),
                                           action_size=env.action_size,
                                           normalize_observations=True,
                                           network_factory=ppo_networks.make_ppo_networks)
    t0, log = time.time(), open(out / "metrics.jsonl", "a")
    segment = {**provenance.record(command), "env_steps_from": done, "env_steps_to": done}
    meta.setdefault("segments", []).append(segment)
    seconds0 = meta["seconds"]

    def save(step, make_policy, params):
        if step:
            ppo_checkpoint.save(out / "checkpoints", done + step, params, config)

    def progress(step, metrics):
        if not step:
            return
        meta["env_steps"] = segment["env_steps_to"] = done + step
        meta["seconds"] = seconds0 + time.time() - t0
        row = {"env_steps": done + step, "wall_s": meta["seconds"],
               **{k: float(v) for k, v in metrics.items()}}
        log.write(json.dumps(row) + "\n")
        log.flush()
        write_atomic(meta_path, json.dumps(meta, indent=2))
        print(f"{done + step:>12,} steps | return {row.get('eval/episode_reward', float('nan')):9.2f}"
              f" | {row.get('training/sps', 0):>9,.0f} steps/s", flush=True)
        if stop() or max_seconds is not None and time.time() - t0 > max_seconds:
            raise _Stop

    try:
        ppo.train(env_name, seed=seed + len(last), progress_fn=progress, policy_params_fn=save,
                  num_evals=num_evals, **{**s, "num_timesteps": left},
                  **({"restore_checkpoint_path": str(last[-1])} if last else {}))
    except _Stop:
        pass
    finally:
        log.close()
    write_atomic(meta_path, json.dumps(meta, indent=2))
    return meta


@dataclasses.dataclass(frozen=True)
class Args:
    env: str | None = option(None, "the task", choices=tuple(envs.TASKS), required=True)
    seed: int = option(0, "brax PPO's seed", check=at_least(0))
    out: str | None = option(None, "the expert's directory; none: runs/expert-ENV")
    num_timesteps: int | None = option(None, "env steps in all; none: the published setting",
                                       check=at_least(1))
    num_envs: int | None = option(None, "parallel envs; none: the published setting",
                                  check=at_least(1))
    num_evals: int = option(20, "evaluations (each writes a checkpoint)", check=at_least(1))
    max_seconds: float | None = option(None, "end this command at the first checkpoint past "
                                       "this many seconds (the same command resumes)",
                                       check=above(0))


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.expert", Args))
        return 0
    compile_cache.enable()
    command = "python -m rail_jax.expert " + " ".join(argv)
    try:
        a = parse(Args, argv)
        overrides = {k: getattr(a, k) for k in ("num_timesteps", "num_envs")
                     if getattr(a, k) is not None}
        ppo.settings(a.env, **overrides)
        out = a.out or f"runs/expert-{a.env}"
        with Signals() as signals:
            meta = train(a.env, out, a.seed, a.max_seconds, a.num_evals, command,
                         stop=lambda: signals.received is not None, **overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"interrupted twice: stopped at once; the same command continues from the last "
              f"checkpoint: {command}", file=sys.stderr)
        return exit_code(e)
    print(f"{out}: {meta['env_steps']:,} of {meta['settings']['num_timesteps']:,} steps in "
          f"{meta['seconds']:.0f} s")
    if signals.received is not None and meta["env_steps"] < meta["settings"]["num_timesteps"]:
        print(f"interrupted at {meta['env_steps']:,} env steps; the same command continues: "
              f"{command}", file=sys.stderr)
        return EXIT_SIGNAL[signals.received]
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
