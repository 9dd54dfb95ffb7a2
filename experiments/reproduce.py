"""Tables 2–3 and Figures 1 and 3 of the paper for one task: GAIL (λ_CVaR = 0) and RAIL
(Table 1's λ_CVaR), several seeds each, trained as one vmapped sweep, then evaluated with the
expert on the true return.

    python experiments/reproduce.py env=reacher [seeds=3] [episodes=50] [many=10000]
        [work=runs/reproduce-NAME] [out=experiments/results/NAME] [max_seconds=S] [until=N]
        [last=K] [evaluate=false] [variants=paper,authors] [key=value ...]

Other key=value settings go to the trainer (num_envs, iterations, expert=...). The sweep resumes
from its checkpoints if `work` already holds one, so a long training spans several commands;
each command trains up to `iterations` and then evaluates. With `max_seconds` a command
that has not reached `iterations` after S seconds of training checkpoints there and exits
without evaluating; the same command again goes on. `until=N` stops the same way at iteration
N (for a batch that must not stop between two checkpoints it evaluates). Every agent is
evaluated with `episodes` stochastic rollouts per seed (the paper's 50) and with `many` (how far the paper's
estimates from 50 trajectories are from the large-sample values); seeds are pooled, and each
seed is also reported alone (`per_seed`), since training seeds vary more than episodes do,
and with two or more seeds `across_seeds` gives the per-seed GR's mean and t-interval.
With `last=K` each imitator's episodes come from its last K checkpoints (the episodes split
evenly, the latest taking any remainder first): a seed's GR then describes where its training
levelled off rather than one checkpoint, whose own GR moves by tens of points between
checkpoints (Reacher, 10 seeds: ±40 between iterations 1,000 and 1,500). They are the K latest
checkpoints a member holds: a command stopped by max_seconds or until among them leaves its own
checkpoint there, which the evaluation then pools too.
The returns are kept in work/eval-cache as they are computed (`cached`), so an evaluation
that a command's time limit cuts off goes on from there in the next. Writes out/table.json,
out/table.md, out/histogram.png (Figure 1), out/training.png (Figure 3), and each member's
`many` episodes' returns and training curve, keyed ARM_seedS, in out/returns.npz (with the
expert's as `expert`) and out/curves.npz, for figures over several tables. `evaluate=false`
trains to `iterations` and stops there; the same command without it then evaluates.

`variants=paper,authors` trains RAIL as the paper has it and as its authors coded it beside
GAIL, one arm each (`rail-paper`, `rail-authors`), in the one sweep (each RAIL member shares its
GAIL twin's initial state, sampling keys and evaluation episodes); each arm is tabled against
GAIL as RAIL is without it, under the results' `arms`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np

from rail_jax import checkpoint, envs, figures, options, policies, provenance, report, runs
from rail_jax.config import VARIANTS, Config, ConfigError, parse_overrides
from rail_jax.demonstrations import SHIPPED
from rail_jax.demonstrations import for_config as load_demos
from rail_jax.options import at_least, option


@dataclasses.dataclass(frozen=True)
class Args:
    seeds: int = option(3, "seeds of GAIL and of RAIL", check=at_least(1))
    episodes: int = option(50, "evaluation episodes of each member", check=at_least(2))
    many: int = option(10_000, "episodes of the large evaluation", check=at_least(2))
    work: str | None = option(None, "the sweep's work directory; none: runs/reproduce-ENV")
    out: str | None = option(None, "the results folder; none: experiments/results/ENV")
    max_seconds: float | None = option(None, "stop training after this many seconds (the same "
                                       "command goes on)")
    until: int | None = option(None, "stop training at this iteration", check=at_least(1))
    last: int = option(1, "evaluate the last this many checkpoints, pooled", check=at_least(1))
    evaluate: bool = option(True, "evaluate once trained")
    variants: tuple[str, ...] | None = option(
        None, "RAIL's variants, one arm each beside GAIL (paper, authors); none: one RAIL arm, "
        "the trainer's variant=", choices=tuple(VARIANTS))


def arm(m) -> str:
    """A member's arm: gail, rail, or rail-VARIANT in a sweep over variants."""
    if m.lambda_cvar == 0.0:
        return "gail"
    return "rail" if getattr(m, "variant", None) is None else f"rail-{m.variant}"


def train(argv: list[str], env: str, seeds: int, work: Path, max_seconds: float | None,
          command: str, until: int | None = None, variants: tuple[str, ...] | None = None):
    if (work / "sweep.json").is_file():
        cfg, ms = runs.parse_sweep([f"resume={work}"] + [a for a in argv if a.startswith("iterations=")])
    else:
        lam = envs.task(env).lambda_cvar
        arms = [f"variant={','.join(variants)}"] if variants else []
        cfg, ms = runs.parse_sweep(argv + [f"lambda_cvar=0,{lam}", f"seeds={seeds}", f"out={work}",
                                           *arms])
    done = runs.train_sweep(cfg, ms, load_demos(cfg), max_seconds=max_seconds, command=command,
                     until=until) is not None
    return cfg, ms, done


def last_steps(run_dir: Path, last: int) -> list[int]:
    """The iterations of a run's last `last` checkpoints, latest first."""
    steps = checkpoint.steps(run_dir)[::-1][:last]
    if len(steps) < last:
        raise ConfigError(f"last={last}: {run_dir} holds {len(steps)} checkpoints ({steps})")
    return steps


def fingerprint(*parts) -> str:
    """A digest of arrays and plain values: what a cached rollout's returns depend on."""
    h = hashlib.sha256()
    for p in parts:
        for x in jax.tree.leaves(p):
            a = np.asarray(x)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()[:20]


def cached(cache: Path | None, key: str, compute, used: list) -> np.ndarray:
    """compute()'s array, kept in cache/KEY.npy with the card that computed it in KEY.json and
    read back there: an evaluation cut off by a device call's time limit goes on where it
    stopped. The key digests everything the returns depend on (the policies' parameters, the
    episode count and the random keys), so a retrained or replaced checkpoint never reads
    another's returns. Records the provenance of each array it hands out in `used`."""
    if cache is None:
        return compute()
    path = cache / f"{key}.npy"
    if not path.is_file():
        t = time.time()
        r = np.asarray(compute())
        # a device call's log then says how far an evaluation it cut off had come
        print(f"eval-cache/{key}: returns {r.shape} in {time.time() - t:.0f} s", flush=True)
        cache.mkdir(parents=True, exist_ok=True)
        (cache / f"{key}.json").write_text(json.dumps(provenance.record("")))
        np.save(cache / f"{key}.tmp.npy", r)
        os.replace(cache / f"{key}.tmp.npy", path)  # a kill mid-save leaves no half file
    info = json.loads((cache / f"{key}.json").read_text())
    used.append({k: info[k] for k in ("card", "jax", "commit", "date")})
    return np.load(path)


def returns(cfg, ms, work: Path, counts: list[int], expert_dir: Path, last: int = 1,
            cache: Path | None = None, used: list | None = None) -> list[dict]:
    """For each n in counts, true returns of n episodes: the expert's (n × seeds) and, per seed,
    GAIL's and RAIL's, split evenly over their last `last` checkpoints. A seed's latest
    checkpoint rolls out with the seed's key itself (so last=1 is its last checkpoint's n
    episodes) and its j-th older one with fold_in(key, j); GAIL and RAIL of one seed share
    those keys (common random numbers), so their difference is the policies' alone: two equal
    policies score equal episodes. Each checkpoint loads once, and all members' j-th
    checkpoints roll out side by side, as one `cached` array (per count and j) in `cache`."""
    used = [] if used is None else used
    key = jax.random.PRNGKey(12345)
    seeds = sorted({m.seed for m in ms})
    expert = policies.load(expert_dir)
    agents = [[policies.load(work / f"member-{i:02d}", step)
               for step in last_steps(work / f"member-{i:02d}", last)] for i in range(len(ms))]
    keys = [jax.random.fold_in(key, m.seed) for m in ms]
    out = []
    for n in counts:
        if n < last:
            raise ConfigError(f"last={last} needs at least as many episodes, got {n}")
        per = [[] for _ in ms]
        for j, part in enumerate(np.array_split(np.arange(n), last)):
            ks = [k if j == 0 else jax.random.fold_in(k, j) for k in keys]
            ags = [a[j] for a in agents]
            rets = cached(cache, fingerprint("members", len(part), ks, [a.params for a in ags]),
                          partial(policies.returns_of, ags, len(part), ks, False), used)
            for p, r in zip(per, rets, strict=True):
                p.append(r)
        m = n * len(seeds)
        t = {"expert": cached(cache, fingerprint("expert", m, key, expert.params),
                              partial(policies.returns, expert, m, key, False), used)}
        for m, p in zip(ms, per, strict=True):
            t.setdefault(arm(m), {})[m.seed] = np.concatenate(p)
        out.append(t)
    return out


def pooled(rets: dict) -> dict:
    return {k: v if k == "expert" else np.concatenate([v[s] for s in sorted(v)])
            for k, v in rets.items()}


def table(rets: dict, alpha: float) -> dict:
    """Table 2's and Table 3's figures, seeds pooled, and under `per_seed` each seed's GAIL
    and RAIL against the same expert episodes."""
    def one(r):
        rep = report.report({"expert": r["expert"], "gail": r["gail"], "run": r["rail"]},
                              alpha=alpha, paired=("gail", "run"))
        rep["rail"] = rep.pop("run")
        keep = ("mean_return", "std_return", "var", "cvar", "rel_var", "rel_cvar")
        t = {k: {m: v for m, v in rep[k].items() if m in keep} for k in ("expert", "gail", "rail")}
        return {**t, "gr_var": rep["gr_var"], "gr_cvar": rep["gr_cvar"]}

    per_seed = {str(s): {k: v for k, v in one({"expert": rets["expert"], "gail": rets["gail"][s],
                                               "rail": rets["rail"][s]}).items() if k != "expert"}
                for s in sorted(rets["gail"])}
    out = {**one(pooled(rets)), "per_seed": per_seed}
    if len(per_seed) >= 2:
        out["across_seeds"] = {k: report.across_runs([r[k]["value"] for r in per_seed.values()])
                               for k in ("gr_var", "gr_cvar")}
    return out


def tables(rets: dict, alpha: float) -> dict:
    """`table` of each RAIL arm against GAIL: the one arm's as it is, or several under `arms`."""
    names = [k for k in rets if k not in ("expert", "gail")]
    one = {a: table({"expert": rets["expert"], "gail": rets["gail"], "rail": rets[a]}, alpha)
           for a in names}
    return one["rail"] if names == ["rail"] else {"arms": one}


def cvar_activity(work: Path, ms, which: str = "rail") -> dict:
    """Per seed of the RAIL arm `which`, how much the CVaR term acted: the iterations whose policy weights
    λ/(1−α)·(R − ν)⁺ were not all zero, the last of them, and the final ν and mean trajectory
    cost R (the weights act only where R ≥ ν, so ν far below R's range, or above it, means
    RAIL trained as GAIL)."""
    out = {}
    for i, m in enumerate(ms):
        if arm(m) != which:
            continue
        rows = [json.loads(x) for x in open(work / f"member-{i:02d}" / "metrics.jsonl")]
        active = [r["iteration"] for r in rows if r["train/cvar_weight_mean"] > 0]
        out[str(m.seed)] = {"active_iterations": len(active),
                            "last_active": active[-1] if active else None,
                            "nu_final": rows[-1]["train/nu"],
                            "trajectory_cost_final": rows[-1]["train/gail_cost_mean"]}
    return out


def markdown(env: str, t: dict, t_many: dict, n: int, many: int, activity: dict,
             steps: list[int] | None = None, which: str = "rail") -> str:
    """Tables 2 and 3 of one RAIL arm (`which`, shown as its rail rows) against GAIL."""
    def cell(x):
        return f"{x['value']:.2f} [{x['ci95'][0]:.2f}, {x['ci95'][1]:.2f}]"

    title = env if which == "rail" else f"{env}, {which} against GAIL"
    lines = [f"## {title}: Table 2 (cost = −return; 95% bootstrap intervals)", ""]
    if steps and len(steps) > 1:
        lines += [f"Each imitator's episodes come from its checkpoints of iterations "
                  f"{', '.join(map(str, sorted(steps)))}, split evenly.", ""]
    lines += [
             "| episodes | agent | mean return | VaR_0.9 | CVaR_0.9 | rel. VaR % | rel. CVaR % |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for label, tab in ((n, t), (many, t_many)):
        for name in ("expert", "gail", "rail"):
            m = tab[name]
            rel = [cell(m[k]) if k in m else "" for k in ("rel_var", "rel_cvar")]
            lines.append(f"| {label} | {name} | {cell(m['mean_return'])} | {cell(m['var'])} | "
                         f"{cell(m['cvar'])} | {rel[0]} | {rel[1]} |")
    lines += ["", "Table 3 (gains in reliability of RAIL over GAIL, %)", "",
              "| episodes | GR-VaR | GR-CVaR |", "| --- | --- | --- |"]
    lines += [f"| {label} | {cell(tab['gr_var'])} | {cell(tab['gr_cvar'])} |"
              for label, tab in ((n, t), (many, t_many))]
    lines += ["", f"Per seed ({many} episodes each; GAIL and RAIL of a seed share their episodes' "
              "random numbers)", "",
              "| seed | GAIL mean return | RAIL mean return | GAIL CVaR_0.9 | RAIL CVaR_0.9 | "
              "GR-VaR % | GR-CVaR % |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for seed, r in t_many["per_seed"].items():
        lines.append(f"| {seed} | {cell(r['gail']['mean_return'])} | "
                     f"{cell(r['rail']['mean_return'])} | {cell(r['gail']['cvar'])} | "
                     f"{cell(r['rail']['cvar'])} | {cell(r['gr_var'])} | {cell(r['gr_cvar'])} |")
    if "across_seeds" in t_many:
        a = t_many["across_seeds"]
        lines += ["", "Across seeds (mean of the per-seed GR, Student-t 95% interval over "
                  "training seeds; runs with GR > 0)", "", "| GR-VaR % | GR-CVaR % |",
                  "| --- | --- |",
                  " ".join(f"| {cell(a[k])} ({a[k]['positive']} of {a[k]['runs']})"
                           for k in ("gr_var", "gr_cvar")) + " |"]
    lines += ["", "RAIL's CVaR term per seed (iterations with non-zero policy weights, the last "
              "of them, final ν and mean trajectory cost R)", "",
              "| seed | active iterations | last active | final ν | final R |",
              "| --- | --- | --- | --- | --- |"]
    lines += [f"| {seed} | {a['active_iterations']} | {a['last_active'] or '–'} | "
              f"{a['nu_final']:.2f} | {a['trajectory_cost_final']:.2f} |"
              for seed, a in activity.items()]
    return "\n".join(lines) + "\n"


def training_curves(work: Path, ms) -> dict[str, list[np.ndarray]]:
    """Per arm, each member's mean training return per iteration (its metrics.jsonl)."""
    out: dict[str, list[np.ndarray]] = {}
    for i, m in enumerate(ms):
        rows = open(work / f"member-{i:02d}" / "metrics.jsonl")
        out.setdefault(arm(m), []).append(
            np.array([json.loads(x)["train/return_mean"] for x in rows], dtype=np.float32))
    return out


def main(argv: list[str]) -> int:
    if options.wants_help(argv):
        print(options.help_text("python experiments/reproduce.py", Args, Config))
        return 0
    own, rest = options.split(argv, Args)
    a = options.parse(Args, own)
    env = parse_overrides(rest).env
    seeds, n, many, n_last, until, max_seconds = a.seeds, a.episodes, a.many, a.last, a.until, a.max_seconds
    if min(n, many) < n_last:  # before training, which an evaluation refused afterwards wastes
        raise ConfigError(f"last={n_last} needs at least as many episodes, got episodes={n} many={many}")
    if a.variants and any(x.startswith("variant=") for x in rest):
        raise ConfigError("variant: give variants= (one RAIL arm each) or variant=, not both")
    work = Path(a.work or f"runs/reproduce-{env}")
    out = Path(a.out or f"experiments/results/{env}")
    out.mkdir(parents=True, exist_ok=True)
    command = "python experiments/reproduce.py " + " ".join(argv)
    cfg, ms, done = train(rest, env, seeds, work, max_seconds, command, until, a.variants)
    last = json.loads((work / "member-00" / "metrics.jsonl").read_text().splitlines()[-1])
    if not done:
        print(f"stopped at iteration {last['iteration']} of {cfg.iterations} (max_seconds or until); "
              f"the same command again goes on from {work}")
        return 0
    if not a.evaluate:
        print(f"trained to iteration {cfg.iterations}; evaluate=false: the same command without it "
              f"evaluates {work}")
        return 0
    expert_dir = Path(cfg.expert).parent if cfg.expert else SHIPPED / env
    steps = last_steps(work / "member-00", n_last)
    used: list = []
    rets, rets_many = returns(cfg, ms, work, [n, many], expert_dir, n_last, work / "eval-cache", used)
    t0 = time.time()
    t, t_many = tables(rets, cfg.alpha), tables(rets_many, cfg.alpha)
    print(f"tables in {time.time() - t0:.0f} s", flush=True)
    names = [k for k in rets if k not in ("expert", "gail")]
    activity = {which: cvar_activity(work, ms, which) for which in names}
    if "arms" in t:  # each arm with its own large-sample table and CVaR activity
        tabled = {"arms": {which: {**t["arms"][which], f"episodes_{many}": t_many["arms"][which],
                                    "cvar_activity": activity[which]} for which in names}}
        md = "\n".join(markdown(env, t["arms"][w], t_many["arms"][w], n, many, activity[w], steps, w)
                       for w in names)
    else:
        tabled = {**t, f"episodes_{many}": t_many, "cvar_activity": activity["rail"]}
        md = markdown(env, t, t_many, n, many, activity["rail"], steps)
    result = {**tabled, "seeds": sorted({m.seed for m in ms}), "episodes": n,
              "lambda_cvar": cfg.lambda_cvar,
              "iterations": cfg.iterations, "evaluated_iterations": sorted(steps),
              "num_envs": cfg.num_envs,
              "expert_trajectories": cfg.expert_trajectories, "expert_dir": os.path.relpath(expert_dir),
              "train_seconds": last["train/wall_s"],
              "training": json.loads((work / "sweep.json").read_text()).get("segments", []),
              # where the rollouts ran: one command's card, or several where calls shared it
              "evaluation": [dict(u) for u in sorted({tuple(sorted(u.items())) for u in used})],
              **provenance.record(command),
              "config": dataclasses.asdict(cfg)}
    (out / "table.json").write_text(json.dumps(result, indent=2))
    (out / "table.md").write_text(md)
    curves = training_curves(work, ms)
    # each member's episodes and curve, small, for figures over several such tables
    np.savez_compressed(out / "returns.npz", **{"expert": rets_many["expert"]}, **{
        f"{k}_seed{s}": r for k, v in rets_many.items() if k != "expert" for s, r in v.items()})
    np.savez_compressed(out / "curves.npz", **{
        f"{k}_seed{m.seed}": c for k, cs in curves.items()
        for m, c in zip([m for m in ms if arm(m) == k], cs, strict=True)})
    figures.histogram(out / "histogram.png", pooled(rets_many))
    figures.convergence(out / "training.png",
                        {k.upper().replace("-", " "): v for k, v in curves.items()})
    print((out / "table.md").read_text())
    print(f"wrote {out}/ (table.json, table.md, histogram.png, training.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
