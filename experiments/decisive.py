"""Issue 78's decisive test put together: GAIL, RAIL as the paper has it and RAIL as its
authors coded it, per task, over every seed of the task's batches, with the pre-registered
tests (experiments/preregistered/decisive-rail-variants.md).

    python experiments/decisive.py [results=experiments/results/decisive]

Each folder under `results` is one batch of `experiments/reproduce.py variants=paper,authors`
(its table.json, returns.npz and curves.npz); the batches of a task are one experiment trained
on other seeds (`report.same_experiment`: their configs equal but for the seed). Writes, per
task, results/TASK.json, results/TASK.md (every seed's row), results/TASK-histogram.png
(Figure 1: every seed's episodes pooled per arm) and results/TASK-convergence.png (Figure 3);
and results/family.json and .md: Holm's adjustment of the primary tests' p-values (one-sided
Wilcoxon signed-rank of GR-CVaR > 0 over seeds) over every task × variant present.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from rail_jax import figures, provenance, report
from rail_jax.options import help_text, option, parse, wants_help

AGENT_KEYS = ("mean_return", "var", "cvar")


@dataclasses.dataclass(frozen=True)
class Args:
    results: str = option("experiments/results/decisive", "the folder of the batches' folders")


def batches(results: Path) -> dict[str, dict[str, dict]]:
    """task → batch folder name → its table.json, every table one of several RAIL arms."""
    out: dict[str, dict[str, dict]] = {}
    for f in sorted(results.glob("*/table.json")):
        t = json.loads(f.read_text())
        if "arms" not in t:
            raise ValueError(f"{f}: not a table of experiments/reproduce.py variants=paper,authors")
        out.setdefault(t["config"]["env"], {})[f.parent.name] = t
    if not out:
        raise ValueError(f"no batch (a folder with table.json) under {results}")
    return out


def combine(task: str, tables: dict[str, dict]) -> dict:
    """One task's batches as one table over all their seeds: per arm and seed GAIL's and RAIL's
    mean return, VaR and CVaR, GR-VaR, GR-CVaR and RAIL's change of the mean return, at the
    largest episode count; across seeds each figure's mean, t-interval and one-sided p-values."""
    names = list(tables)
    one = report.same_experiment({**tables[names[0]], **next(iter(tables[names[0]]["arms"].values()))})
    for n in names[1:]:
        if report.same_experiment({**tables[n], **next(iter(tables[n]["arms"].values()))}) != one:
            raise ValueError(f"{task}: batch {n} is not the experiment {names[0]} is (config but "
                             "the seed, evaluated iterations or episode count differ)")
        if set(tables[n]["arms"]) != set(tables[names[0]]["arms"]):
            raise ValueError(f"{task}: batch {n} has arms {sorted(tables[n]['arms'])}, "
                             f"{names[0]} {sorted(tables[names[0]]['arms'])}")
    seeds = [s for n in names for s in tables[n]["seeds"]]
    if len(set(seeds)) < len(seeds):
        raise ValueError(f"{task}: batches {', '.join(names)} share seeds ({sorted(seeds)})")
    many = f"episodes_{one['episodes']}"
    arms = {}
    for a in tables[names[0]]["arms"]:
        per_seed, activity = {}, {}
        for n in names:
            arm = tables[n]["arms"][a]
            for s, r in arm[many]["per_seed"].items():
                row = {who: {k: r[who][k]["value"] for k in AGENT_KEYS} for who in ("gail", "rail")}
                per_seed[s] = {**row, "gr_var": r["gr_var"]["value"], "gr_cvar": r["gr_cvar"]["value"],
                               "mean_return_change": row["rail"]["mean_return"] - row["gail"]["mean_return"]}
            activity.update(arm["cvar_activity"])
        rows = [per_seed[str(s)] for s in sorted(seeds)]
        arms[a] = {"per_seed": {str(s): per_seed[str(s)] for s in sorted(seeds)},
                   "across_seeds": {k: report.across_runs([r[k] for r in rows])
                                    for k in ("gr_cvar", "gr_var", "mean_return_change")},
                   "cvar_activity": {str(s): activity[str(s)] for s in sorted(seeds)},
                   # RAIL equal to its twin (the term never acted): dropped by the signed-rank test
                   "gr_cvar_zero_seeds": sum(r["gr_cvar"] == 0.0 for r in rows)}
    t0 = tables[names[0]]
    return {"task": task, "seeds": sorted(seeds), "arms": arms, "episodes": one["episodes"],
            "evaluated_iterations": one["evaluated_iterations"], "iterations": t0["iterations"],
            "lambda_cvar": t0["lambda_cvar"], "num_envs": t0["num_envs"], "batches": names,
            "training": [dict(seg, batch=n) for n in names for seg in tables[n]["training"]],
            "evaluation": [dict(e, batch=n) for n in names for e in tables[n]["evaluation"]],
            "config": one["config"]}


def family(combined: dict[str, dict]) -> dict:
    """Holm over every task × variant of the primary one-sided Wilcoxon p-values (and, as a
    secondary, of the t-tests')."""
    ps = {t: {f"{task}/{a}": c["arms"][a]["across_seeds"]["gr_cvar"][t]
              for task, c in combined.items() for a in c["arms"]} for t in ("p_wilcoxon", "p_t")}
    return {"figure": "gr_cvar", "tests": sorted(ps["p_wilcoxon"]),
            **{t: {"raw": p, "holm": report.holm(p)} for t, p in ps.items()}}


def markdown(c: dict, fam: dict) -> str:
    def ci(x, f="{:+.1f}"):
        return f"{f.format(x['value'])} [{f.format(x['ci95'][0])}, {f.format(x['ci95'][1])}]"

    ss = c["seeds"]
    seeds = f"{ss[0]}–{ss[-1]}" if ss == list(range(ss[0], ss[-1] + 1)) else ", ".join(map(str, ss))
    lines = [f"# {c['task']}: GAIL against RAIL as published and as coded", "",
             f"Seeds {seeds} ({len(c['seeds'])}), λ_CVaR {c['lambda_cvar']}, "
             f"{c['iterations']} iterations; {c['episodes']:,} stochastic episodes per imitator and "
             f"seed from its checkpoints of iterations {', '.join(map(str, c['evaluated_iterations']))}. "
             "GR in %, above 0 when RAIL's cost tail is lighter than its GAIL twin's; "
             "p one-sided, over seeds.", ""]
    for a, arm in c["arms"].items():
        x, key = arm["across_seeds"], f"{c['task']}/{a}"
        lines += [f"## {a}", "",
                  f"GR-CVaR {ci(x['gr_cvar'])} ({x['gr_cvar']['positive']} of {x['gr_cvar']['runs']} "
                  f"above 0, {arm['gr_cvar_zero_seeds']} exactly 0), "
                  f"p Wilcoxon {x['gr_cvar']['p_wilcoxon']:.4f} (Holm over "
                  f"{len(fam['tests'])}: {fam['p_wilcoxon']['holm'][key]:.4f}), p t "
                  f"{x['gr_cvar']['p_t']:.4f}; GR-VaR {ci(x['gr_var'])}; mean return "
                  f"{ci(x['mean_return_change'])} against GAIL.", "",
                  "| seed | GAIL mean | RAIL mean | change | GAIL CVaR | RAIL CVaR | GR-VaR | GR-CVaR "
                  "| CVaR term active (iterations) | final ν |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for s, r in arm["per_seed"].items():
            act = arm["cvar_activity"][s]
            lines.append(f"| {s} | {r['gail']['mean_return']:.1f} | {r['rail']['mean_return']:.1f} | "
                         f"{r['mean_return_change']:+.1f} | {r['gail']['cvar']:.1f} | "
                         f"{r['rail']['cvar']:.1f} | {r['gr_var']:+.1f} | {r['gr_cvar']:+.1f} | "
                         f"{act['active_iterations']} | {act['nu_final']:.2f} |")
        lines.append("")
    return "\n".join(lines)


def draw(results: Path, task: str, c: dict) -> None:
    """Figures 1 and 3 of a task from its batches' returns.npz and curves.npz."""
    rets: dict[str, list] = {}
    curves: dict[str, list] = {}
    for n in c["batches"]:
        with np.load(results / n / "returns.npz") as r, np.load(results / n / "curves.npz") as cv:
            rets.setdefault("expert", []).append(r["expert"])
            for who in ["gail", *c["arms"]]:
                for s in sorted(x for x in c["seeds"] if f"{who}_seed{x}" in r):
                    rets.setdefault(who, []).append(r[f"{who}_seed{s}"])
                    curves.setdefault(who.upper().replace("-", " "), []).append(cv[f"{who}_seed{s}"])
    figures.histogram(results / f"{task}-histogram.png",
                      {k: np.concatenate(v) for k, v in rets.items()},
                      title=f"{task}, {len(c['seeds'])} seeds pooled")
    figures.convergence(results / f"{task}-convergence.png", curves, title=task)


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python experiments/decisive.py", Args))
        return 0
    try:
        results = Path(parse(Args, argv).results)
        combined = {task: combine(task, tables) for task, tables in batches(results).items()}
        for task, c in combined.items():
            for n in c["batches"]:
                for f in ("returns.npz", "curves.npz"):
                    if not (results / n / f).is_file():
                        raise ValueError(f"{task}: batch {n} has no {f}")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    fam = family(combined)
    command = " ".join(["python experiments/decisive.py", *argv])
    record = {k: v for k, v in provenance.record(command).items() if k in ("commit", "date", "command")}
    for task, c in combined.items():
        (results / f"{task}.json").write_text(json.dumps({**c, "family": fam, "made": record}, indent=2))
        (results / f"{task}.md").write_text(markdown(c, fam))
        draw(results, task, c)
    (results / "family.json").write_text(json.dumps({**fam, "made": record}, indent=2))
    lines = ["| test | p Wilcoxon | Holm | p t | Holm |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {k} | " + " | ".join(f"{fam[t]['raw'][k]:.4f} | {fam[t]['holm'][k]:.4f}"
                                       for t in ("p_wilcoxon", "p_t")) + " |" for k in fam["tests"]]
    (results / "family.md").write_text(
        f"One-sided p of GR-CVaR > 0 over seeds, Holm over the {len(fam['tests'])} tests present\n\n"
        + "\n".join(lines) + "\n")
    print((results / "family.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
