"""λ_CVaR × α × disc_lr × seed sweeps as one vmapped, jitted program.

    python -m rail_jax.sweep env=hopper lambda_cvar=0,0.25,0.5,0.75 seeds=4 [alpha=0.9]
        [disc_lr=0.01,0.0001] [key=value ...]

λ_CVaR, α, the discriminator's step size and the seed are traced leaves of each member's
TrainState, so `jax.vmap(train_step)` runs every member in one compiled program; shape-setting
settings (num_envs, episode length, network sizes) are shared. Each member's directory
out/member-NN/ is a run directory like rail_jax.train's (config.json, metrics.jsonl, orbax
checkpoints every checkpoint_every iterations and at the end), so rail_jax.evaluate takes it;
`resume=DIR [iterations=N]` continues every member from its last checkpoint (out/sweep.json
keeps the config and the members). The sweep writes summary.json, summary.md and summary.png
(final mean return and CVaR_0.9 of the true cost against λ_CVaR, mean ± std over seeds).
"""

from __future__ import annotations

import sys

from rail_jax import compile_cache, demonstrations, distributed, options, rundir
from rail_jax.config import Config, ConfigError
from rail_jax.options import wants_help
from rail_jax.rundir import RunStopped
from rail_jax.runs import Grid, done_iterations, parse_sweep, train_sweep


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(options.help_text("python -m rail_jax.sweep", Grid, Config, usage="lambda_cvar=L1,L2,.. "
                                "[alpha=A1,..] [disc_lr=R1,..] [seeds=N] [key=value ...]"))
        return 0
    compile_cache.enable()
    try:
        cfg, ms = parse_sweep(argv)
        distributed.initialize(cfg)  # before anything touches a device
        if cfg.resume is not None:
            rundir.check_iterations(cfg, done_iterations(cfg, len(ms)))
        expert = demonstrations.for_config(cfg) if cfg.reward == "gail" else None
        train_sweep(cfg, ms, expert, command="python -m rail_jax.sweep " + " ".join(argv))
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunStopped as e:
        print(str(e), file=sys.stderr)
        return e.code
    except KeyboardInterrupt as e:
        print("interrupted twice: stopped at once; continue from the newest checkpoint with: "
              f"python -m rail_jax.sweep resume={cfg.out}", file=sys.stderr)
        return rundir.exit_code(e)
    if distributed.is_writer():
        print(f"results in {cfg.out}/ (member-NN/, summary.json, summary.md, summary.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
