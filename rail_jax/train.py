"""Trains RAIL (or GAIL with lambda_cvar=0, or an expert with reward=env) on one task.

    python -m rail_jax.train env=hopper lambda_cvar=0.5 seed=0 num_envs=2048 iterations=500 \
        expert=PATH out=DIR          # python -m rail_jax.train --help lists every key

The run directory holds config.json (resolved), metrics.jsonl (one line per iteration) and
orbax checkpoints; resume=DIR continues a run from its last checkpoint.
"""

from __future__ import annotations

import sys

from rail_jax import compile_cache, demonstrations, distributed, rundir
from rail_jax.config import ConfigError, help_text
from rail_jax.options import wants_help
from rail_jax.rundir import RunStopped
from rail_jax.runs import check_resume, load_config, train_one


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.train"))
        return 0
    compile_cache.enable()
    try:
        cfg = load_config(argv)
        distributed.initialize(cfg)  # before anything touches a device
        if cfg.resume is not None:
            check_resume(cfg)
        # A bad expert file must fail before anything is written.
        expert = demonstrations.for_config(cfg) if cfg.reward == "gail" else None
        out = train_one(cfg, expert)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunStopped as e:
        print(str(e), file=sys.stderr)
        return e.code
    except KeyboardInterrupt as e:
        print("interrupted twice: stopped at once; continue from the newest checkpoint with: "
              f"python -m rail_jax.train resume={cfg.out}", file=sys.stderr)
        return rundir.exit_code(e)
    if distributed.is_writer():
        print(f"results in {out}/ (config.json, metrics.jsonl, checkpoints/)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
