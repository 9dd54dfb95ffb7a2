"""A run directory trained: one run (`train_one`) or a sweep's members (`train_sweep`), with the
command-line parsing both commands share. rail_jax.train and rail_jax.sweep are thin shells
over these; studies (experiments/) call them directly.

One run's directory holds config.json (resolved), metrics.jsonl (one line per iteration),
TensorBoard events and orbax checkpoints; a sweep's holds one such directory a member
(member-NN/), sweep.json (the config, the members and each command's iterations) and
summary.{json,md,png}.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from rail_jax import (
    checkpoint,
    demonstrations,
    distributed,
    envs,
    learner,
    loop,
    options,
    provenance,
    rundir,
)
from rail_jax.config import VARIANTS, Config, ConfigError, from_dict, parse_overrides, record
from rail_jax.members import (
    Member,
    check_members,
    env_devices,
    grid,
    init_states,
    make_step,
    member,
    member_config,
    placed_devices,
    spread,
    spread_envs,
    stack,
    sweep_out_shardings,
)
from rail_jax.options import at_least, option
from rail_jax.rundir import write_atomic


def load_config(argv: list[str]) -> Config:
    """The run's resolved config from `key=value` args; with resume=DIR, DIR's config underneath.
    Checks, before anything is written, that a new run's out= can hold it and that a resume's
    overrides keep what its checkpoints were trained with."""
    cfg = parse_overrides(argv)
    if cfg.resume is not None:
        path = Path(cfg.resume) / "config.json"
        try:
            base = from_dict(json.loads(path.read_text()))
        except (OSError, ValueError, TypeError) as e:
            raise ConfigError(f"resume: cannot read {path} ({e})") from None
        return rundir.resumed(argv, base, cfg.resume)
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    rundir.check_out(Path(cfg.out), cfg.overwrite)
    return cfg.resolved()


def check_resume(cfg: Config) -> int:
    """The iteration a resumed run restarts from; ConfigError if it has nothing to do."""
    held = checkpoint.steps(cfg.out)
    if not held:
        raise ConfigError(f"resume: {cfg.out} holds no checkpoint")
    rundir.check_iterations(cfg, held[-1])
    return held[-1]


class Progress:
    """One line an iteration: elapsed time, then speed and an ETA from the iterations after the
    first of this command (which includes compiling), then the learning figures."""

    def __init__(self, total: int):
        self.total, self.first = total, None

    def timing(self, it: int, wall: float, steps: float, steps_per_s: float) -> str:
        """Elapsed time, s/it and ETA, and env steps/s: averaged over this command's iterations
        after its first, since one iteration's own figure swings (the one after a checkpoint
        waits for the state's transfer to the host); the first iteration's own before that."""
        if self.first is None:
            self.first = (it, wall, steps)
        i0, w0, s0 = self.first
        if it > i0:
            per = (wall - w0) / (it - i0)
            timing = f"{per:6.2f} s/it | ETA {_clock(per * (self.total - it))}"
            steps_per_s = (steps - s0) / max(wall - w0, 1e-9)
        else:
            timing = "first iteration (compiles)"
        return f"{_clock(wall)} | {timing} | {steps_per_s:>10,.0f} env steps/s"

    def __call__(self, it: int, m: dict) -> None:
        timing = self.timing(it, m["train/wall_s"], m["train/env_steps"], m["train/steps_per_s"])
        print(f"it {it:>5}/{self.total} | {timing} | return {m['train/return_mean']:9.2f} | "
              f"CVaR0.9 cost {m['train/true_cost_cvar']:9.2f} | nu {m['train/nu']:8.3f} | "
              f"kl {m['train/kl']:.4f}", flush=True)


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def train_one(cfg: Config, expert: learner.Demos | None = None,
        progress_fn: Callable[[int, dict], None] | None = None) -> Path:
    """Trains to cfg.iterations, writing the run directory; returns its path. Raises RunStopped
    (after saving a checkpoint of the last good iteration) on SIGINT/SIGTERM or a non-finite
    loss, KL, ν or parameter, and ConfigError if a resumed run's checkpoints do not restore.
    Over several processes (cfg.coordinator) each calls it alike; process 0 writes."""
    distributed.initialize(cfg)
    env_devices(cfg.num_envs, cfg.devices)  # an env count that does not split, refused first
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = demonstrations.for_config(cfg)
    out = Path(cfg.out)
    state = learner.init_state(cfg, env, jax.random.PRNGKey(cfg.seed))
    if cfg.resume is not None:
        try:
            restored, at = checkpoint.restore_newest(out, state, warn=lambda w: print(w, file=sys.stderr))
        except ValueError as e:
            raise ConfigError(f"resume: {e}") from None
        if restored is None:
            raise ConfigError(f"resume: {out} holds no checkpoint")
        state = restored
    state, env_sharding, out_shardings = spread_envs(state, cfg.num_envs, cfg.devices)
    distributed.barrier("checked")  # every process restored and checked before one writes
    if distributed.is_writer():
        if cfg.resume is not None:
            checkpoint.delete_after(out, at)  # skipped damaged ones; this run saves those anew
        elif cfg.overwrite and out.is_dir():
            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "config.json", json.dumps(_record(cfg), indent=2))

    step = jax.jit(learner.make_train_step(cfg, env, expert, env_sharding=env_sharding),
                   out_shardings=out_shardings)
    loop.train(cfg, [out], state, step, stacked=False, resumed=cfg.resume is not None,
               resume_command=f"python -m rail_jax.train resume={out}",
               progress_fn=progress_fn or Progress(cfg.iterations))
    return out


def train_sweep(cfg: Config, ms: list[Member], expert=None, progress=True,
        max_seconds: float | None = None, command: str | None = None,
        until: int | None = None) -> dict | None:
    """Trains all members for cfg.iterations; returns (and writes) the summary. With
    `max_seconds`, stops at the first iteration past that many seconds of this call, and with
    `until` at that iteration at the latest; either saves a checkpoint there and returns None
    if cfg.iterations is not reached (resume goes on). sweep.json lists each call's iterations
    with its card, commit (at its start) and `command`. Raises RunStopped, after a checkpoint
    of the last good iteration, on SIGINT/SIGTERM or a non-finite value in any member. Over
    several processes (cfg.coordinator) each calls it alike; process 0 writes, and the others
    return None."""
    distributed.initialize(cfg)
    env = envs.make(cfg.env)
    if cfg.reward == "gail" and expert is None:
        expert = demonstrations.for_config(cfg)
    out = Path(cfg.out)
    dirs = [out / f"member-{i:02d}" for i in range(len(ms))]
    states = init_states(cfg, env, ms)
    if cfg.resume is not None:
        states, restored = _restore_members(states, dirs)
    start = int(states.iteration[0])
    # before anything is written: a device count that cannot hold the sweep is refused
    states, pad = spread(states, cfg.devices)
    distributed.barrier("checked")  # every process restored and checked before one writes
    writes = distributed.is_writer()
    if writes:
        if cfg.resume is not None:  # members one checkpoint ahead of the others
            for d in dirs:
                checkpoint.delete_after(d, restored)
        elif cfg.overwrite and out.is_dir():
            shutil.rmtree(out)
        for d, m in zip(dirs, ms, strict=True):
            d.mkdir(parents=True, exist_ok=True)
            write_atomic(d / "config.json", json.dumps(_record(member_config(cfg, m)), indent=2))
    meta_path = out / "sweep.json"
    segments = json.loads(meta_path.read_text()).get("segments", []) if cfg.resume else []
    meta = {"config": _record(cfg), "members": [dataclasses.asdict(m) for m in ms],
            "segments": segments}
    if writes:
        write_atomic(meta_path, json.dumps(meta, indent=2))
    # the commit that trains, read now: a result written later must not name a commit made
    # while it ran
    started = provenance.record(command or " ".join(sys.argv))

    clock = Progress(cfg.iterations)

    def show(it, m):
        if progress:
            ret = m["train/return_mean"]  # NaN in members where no episode ended
            mean = ret[np.isfinite(ret)].mean() if np.isfinite(ret).any() else np.nan
            timing = clock.timing(it, m["train/wall_s"].max(), m["train/env_steps"].sum(),
                                  m["train/steps_per_s"].sum())
            print(f"it {it:>5}/{cfg.iterations} | {len(ms)} members | {timing} | return "
                  f"{mean:9.2f}", flush=True)

    if pad and progress and writes:
        print(f"{len(ms)} members over {len(ms) + pad} slots on "
              f"{len(placed_devices(cfg.devices))} devices: {pad} padding, dropped", flush=True)
    try:
        step = jax.jit(make_step(cfg, env, expert, ms), out_shardings=sweep_out_shardings(states))
        it = loop.train(cfg, dirs, states, step, stacked=True,
                        resumed=cfg.resume is not None, resume_command=f"python -m rail_jax.sweep "
                        f"resume={out}", progress_fn=show, end=until, max_seconds=max_seconds)
    finally:
        saved = max(checkpoint.steps(dirs[0]), default=0) if writes else 0
        if saved > start:
            segments.append({**started, "iterations": f"{start + 1}-{saved}"})
            write_atomic(meta_path, json.dumps(meta, indent=2))
    if it < cfg.iterations or not writes:
        return None
    final = [json.loads((d / "metrics.jsonl").read_text().splitlines()[-1]) for d in dirs]
    return write_summary(out, ms, {k: np.array([f[k] for f in final]) for k in final[0]})


def _restore_members(states, dirs: list[Path]):
    """(every member's checkpoint of the last iteration that all of them hold, stacked; that
    iteration). A command killed while it saved leaves some members one checkpoint ahead; the
    caller deletes those newer ones, since the resumed run trains those iterations again and
    saves them anew."""
    held = [checkpoint.steps(d) for d in dirs]
    if not all(held):
        raise ConfigError(f"resume: {dirs[[bool(h) for h in held].index(False)]} holds no checkpoint")
    common = set.intersection(*map(set, held))
    if not common:
        raise ConfigError(f"resume: no iteration is checkpointed in every member of "
                          f"{dirs[0].parent}; start it anew with overwrite=true")
    step = max(common)
    return stack([checkpoint.restore(d, member(states, i), step) for i, d in enumerate(dirs)]), step


def _record(cfg: Config) -> dict:
    """config.json's content: cfg with the devices and processes this command runs on."""
    return record(cfg, len(placed_devices(cfg.devices)), jax.process_count())


def write_summary(out: Path, ms: list[Member], final: dict) -> dict:
    rows = []
    setting = lambda m: (m.lambda_cvar, m.alpha, m.disc_lr, m.variant)  # noqa: E731
    for lam, alpha, disc_lr, variant in dict.fromkeys(map(setting, ms)):
        idx = [i for i, m in enumerate(ms) if setting(m) == (lam, alpha, disc_lr, variant)]
        ret, cv = final["train/return_mean"][idx], final["train/true_cost_cvar"][idx]
        rows.append(dict(lambda_cvar=lam, alpha=alpha, disc_lr=disc_lr, variant=variant,
                         seeds=[ms[i].seed for i in idx],
                         return_mean=float(ret.mean()), return_std=float(ret.std()),
                         cvar_mean=float(cv.mean()), cvar_std=float(cv.std())))
    summary = {"members": [dataclasses.asdict(m) for m in ms], "rows": rows}
    write_atomic(out / "summary.json", json.dumps(summary, indent=2))
    lines = ["| λ_CVaR | variant | α | disc_lr | seeds | final mean return | final CVaR_α of true cost |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r['lambda_cvar']} | {r['variant'] or '—'} | {r['alpha']} | {r['disc_lr']} | "
              f"{len(r['seeds'])} | {r['return_mean']:.2f} ± {r['return_std']:.2f} | "
              f"{r['cvar_mean']:.2f} ± {r['cvar_std']:.2f} |" for r in rows]
    write_atomic(out / "summary.md", "\n".join(lines) + "\n")
    _plot_summary(out / "summary.png", rows)
    return summary


def _plot_summary(path: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    several_lrs = len({r["disc_lr"] for r in rows}) > 1
    curve = lambda r: (r["alpha"], r["disc_lr"], r["variant"])  # noqa: E731
    for alpha, disc_lr, variant in dict.fromkeys(map(curve, rows)):
        # every variant's curve starts from GAIL's point, which they share (members.grid)
        sel = [r for r in rows if (r["alpha"], r["disc_lr"]) == (alpha, disc_lr)
               and (r["variant"] == variant or r["lambda_cvar"] == 0)]
        lam = [r["lambda_cvar"] for r in sel]
        label = (f"α={alpha}" + (f", disc_lr={disc_lr}" if several_lrs else "")
                 + (f", {variant}" if variant else ""))
        for ax, key in zip(axes, ("return", "cvar"), strict=True):
            ax.errorbar(lam, [r[f"{key}_mean"] for r in sel], yerr=[r[f"{key}_std"] for r in sel],
                        marker="o", capsize=3, label=label)
    axes[0].set(xlabel="λ_CVaR", ylabel="final mean true return")
    axes[1].set(xlabel="λ_CVaR", ylabel="final CVaR_α of true cost")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


VARIANT_KEYS = {k for v in VARIANTS.values() for k in v}


@dataclasses.dataclass(frozen=True)
class Grid:
    lambda_cvar: tuple[float, ...] | None = option(
        None, "λ_CVaR of the members, comma-separated; none: the task's Table 1 value",
        check=at_least(0))
    alpha: tuple[float, ...] | None = option(None, "α of the members, comma-separated; none: 0.9",
                                             check=options.within(0, 1))
    disc_lr: tuple[float, ...] | None = option(
        None, "the discriminator's Adam step sizes of the members, comma-separated; none: the "
        "task's preset", check=options.above(0))
    variant: tuple[str, ...] | None = option(
        None, "the RAIL members' variants, comma-separated (paper, authors: config.VARIANTS), "
        "each with every λ_CVaR > 0; GAIL (λ_CVaR = 0) trains once a seed; one value: the "
        "trainer's variant=", choices=tuple(VARIANTS))
    seeds: int = option(1, "seeds of each (λ_CVaR, α, disc_lr, variant): seed, seed+1, ...",
                        check=at_least(1))


def resumed_sweep(run_dir: str, argv: list[str]) -> tuple[Config, list[Member]]:
    """The config (run_dir's own under argv's overrides) and members of a sweep to resume."""
    path = Path(run_dir) / "sweep.json"
    try:
        saved = json.loads(path.read_text())
        base, ms = from_dict(saved["config"]), [Member(**m) for m in saved["members"]]
    except (OSError, ValueError, TypeError, KeyError) as e:
        raise ConfigError(f"resume: cannot read {path} ({e})") from None
    return rundir.resumed(argv, base, run_dir), ms


def done_iterations(cfg: Config, n: int) -> int:
    """The last iteration every one of a sweep's n members has checkpointed (0: none)."""
    held = [set(checkpoint.steps(Path(cfg.out) / f"member-{i:02d}")) for i in range(n)]
    return max(set.intersection(*held), default=0)


def parse_sweep(argv: list[str]) -> tuple[Config, list[Member]]:
    """The sweep's config and members from its command line; checks, before anything is
    written, that a new sweep's out= can hold it and that a resume has something to do."""
    own, rest = options.split(argv, Grid)
    g = options.parse(Grid, own)
    variants = g.variant or (None,)
    if len(variants) == 1 and variants[0] is not None:  # one variant: the run's own setting
        rest, variants = [*rest, f"variant={variants[0]}"], (None,)
    elif len(variants) > 1:
        beside = [a.partition("=")[0] for a in rest if a.partition("=")[0] in VARIANT_KEYS]
        if beside:
            raise ConfigError(f"{beside[0]}: each of several variants sets it; give one "
                              f"variant= to change its keys")
    cfg = parse_overrides(rest)
    if cfg.resume is not None:
        if own:
            raise ConfigError(f"{own[0].partition('=')[0]}: a resumed sweep keeps its members")
        return resumed_sweep(cfg.resume, rest)
    cfg = cfg.resolved()
    if cfg.out is None:
        cfg = dataclasses.replace(cfg, out=f"runs/sweep-{cfg.env}-{time.strftime('%Y%m%d-%H%M%S')}")
    rundir.check_out(Path(cfg.out), cfg.overwrite)
    seeds = [cfg.seed + i for i in range(g.seeds)]
    ms = grid(g.lambda_cvar or [cfg.lambda_cvar], g.alpha or [cfg.alpha], seeds,
              g.disc_lr or [cfg.disc_lr], variants)
    check_members(cfg, ms)
    return cfg, ms
