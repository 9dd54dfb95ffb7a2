"""A copy of a sweep's work directory that holds only what its evaluation reads, small enough
for one device call to carry an evaluation window of a large sweep.

    python experiments/eval_pack.py work=runs/reproduce-hopper-40seeds steps=450,475,500 \
        out=runs/pack/reproduce-hopper-40seeds

Each member's checkpoints of `steps` are saved again with the critic's, the discriminator's and
their optimizers' arrays zeroed; the policy, the normalizer, ν and the rest stay as they were,
so the copy's policies roll out exactly as the original's (a rollout reads nothing else) and
its checkpoints still restore as a TrainState. Zeros compress to nothing: one iteration's
checkpoints of 80 Hopper members take 4.7 MB compressed instead of 25.7, so their window of
three and the logs (20.5 MB) fit in one call beside the lean wheels. Configs, logs, sweep.json
and eval-cache are copied as they are. The copy is marked (`eval-only.json`), and
`rail_jax.sweep` refuses to train from it: a zeroed discriminator would train on silently.
The original stays the record.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

from rail_jax import checkpoint, envs, learner
from rail_jax.config import ConfigError, from_dict
from rail_jax.sweep import EVAL_ONLY

ZEROED = ("value", "disc", "value_opt", "disc_opt")


def strip(state):
    """The state with what no rollout reads zeroed."""
    return state.replace(**{f: jax.tree.map(jnp.zeros_like, getattr(state, f)) for f in ZEROED})


def pack(work: Path, steps: list[int], out: Path) -> None:
    n = len(json.loads((work / "sweep.json").read_text())["members"])
    if out.exists():
        raise ConfigError(f"{out} exists; pack into a new directory")
    for i in range(n):
        src, dst = work / f"member-{i:02d}", out / f"member-{i:02d}"
        missing = sorted(set(steps) - set(checkpoint.steps(src)))
        if missing:
            raise ConfigError(f"{src} holds no checkpoint of iterations {missing}")
        dst.mkdir(parents=True)
        for f in ("config.json", "metrics.jsonl"):
            shutil.copy2(src / f, dst / f)
        cfg = from_dict(json.loads((src / "config.json").read_text()))
        like = jax.eval_shape(lambda cfg=cfg: learner.init_state(cfg, envs.make(cfg.env),
                                                                 jax.random.PRNGKey(0)))
        with checkpoint.manager(dst, max_to_keep=len(steps)) as mngr:
            for s in sorted(steps):
                checkpoint.save(mngr, s, strip(checkpoint.restore(src, like, s)))
    shutil.copy2(work / "sweep.json", out / "sweep.json")
    if (work / "eval-cache").is_dir():
        shutil.copytree(work / "eval-cache", out / "eval-cache")
    (out / EVAL_ONLY).write_text(json.dumps(
        {"source": str(work), "steps": sorted(steps), "zeroed": list(ZEROED)}, indent=2))


def main(argv: list[str]) -> int:
    args = dict(a.partition("=")[::2] for a in argv)
    if set(args) != {"work", "steps", "out"}:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    pack(Path(args["work"]), [int(s) for s in args["steps"].split(",")], Path(args["out"]))
    print(f"packed {args['work']} (iterations {args['steps']}) into {args['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
