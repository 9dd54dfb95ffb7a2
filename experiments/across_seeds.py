"""GR-VaR and GR-CVaR across training seeds for every committed reproduction.

    python experiments/across_seeds.py [results=experiments/results] [out=experiments/results/across-seeds]
        [join=A+B[,C+D ...]] [holm=A,B[,C ...]]

Each `table.json` pools its seeds and bootstraps episodes, so its intervals hold the luck of
the evaluation episodes but not of training. This reads each table's per-seed GR at its
largest episode count and gives their mean with a Student-t interval over seeds
(`report.across_runs`), beside the pooled figure, and one-sided p-values of GR-CVaR > 0
over seeds, as out.json and out.md. It reads the
committed tables only; nothing is rolled out again.

`join=A+B` adds a row `A+B` whose interval is over the seeds of both A and B: the same
experiment (its config but for the seed, the evaluated iterations, the episode count) trained
and evaluated again on other seeds, so a replication narrows the interval over seeds. It has no
pooled figure, since the tables keep no episodes to pool.

A table of several RAIL arms (`reproduce.py variants=paper,authors`) gives a row per arm,
`NAME/rail-paper` and `NAME/rail-authors`, each against the GAIL the table trained with them;
`join` and `holm` name those rows like any other.

`holm=A,B,C` adds Holm's adjustment of those rows' one-sided p-values (`holm`): each task's
row tests the paper's claim for that task, and the pre-registered batches (Hopper, Walker2d,
HalfCheetah) report the adjustment over the tasks tested so far.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from rail_jax import provenance, report
from rail_jax.options import help_text, option, parse, wants_help
from rail_jax.report import holm, same_experiment

KEYS = ("gr_var", "gr_cvar")


def summarize(table: dict) -> dict:
    many = max((k for k in table if k.startswith("episodes_")), key=lambda k: int(k[9:]))
    t = table[many]
    per = {k: [r[k]["value"] for r in t["per_seed"].values()] for k in KEYS}
    return {"seeds": table["seeds"], "episodes": int(many[9:]), "num_envs": table["num_envs"],
            "trained_on": sorted({seg["card"] for seg in table["training"]}),
            "pooled": {k: t[k] for k in KEYS}, "per_seed": per,
            "across_seeds": {k: report.across_runs(v) for k, v in per.items()}}


def arm_tables(name: str, table: dict) -> dict:
    """One table per RAIL arm of a table that holds several (NAME/ARM), the sweep's record
    (seeds, envs, cards, config) shared; a table of one RAIL arm as it is."""
    if "arms" not in table:
        return {name: table}
    return {f"{name}/{a}": {**table, **arm} for a, arm in table["arms"].items()}


def _check_names(arg: str, sep: str, names: list[str], known: dict, what: str) -> None:
    if len(names) < 2:
        raise ValueError(f"{arg}: {sep.join(names)} names one {what.split()[0]}; "
                         f"name two or more, separated by '{sep}'")
    missing = [n for n in names if n not in known]
    if missing:
        raise ValueError(f"{arg}: no {what} named {', '.join(missing)}")


def join(tables: dict, names: list[str]) -> dict:
    """One row over the seeds of several tables of the same experiment."""
    _check_names("join", "+", names, tables, "table with two or more seeds")
    first = same_experiment(tables[names[0]])
    for n in names[1:]:
        if same_experiment(tables[n]) != first:
            raise ValueError(f"join: {n} is not the experiment {names[0]} is (config but the "
                             "seed, evaluated iterations or episode count differ)")
    seeds = [s for n in names for s in tables[n]["seeds"]]
    if len(set(seeds)) < len(seeds):
        raise ValueError(f"join: {'+'.join(names)} share seeds ({sorted(seeds)})")
    rows = [summarize(tables[n]) for n in names]
    per = {k: [v for r in rows for v in r["per_seed"][k]] for k in KEYS}
    return {"seeds": seeds, "episodes": first["episodes"], "num_envs": rows[0]["num_envs"],
            "trained_on": sorted({c for r in rows for c in r["trained_on"]}),
            "pooled": None, "per_seed": per, "joins": names,
            "across_seeds": {k: report.across_runs(v) for k, v in per.items()}}


def holm_rows(rows: dict, names: list[str]) -> dict:
    _check_names("holm", ",", names, rows, "row")
    return {"runs": names, "figure": "gr_cvar",
            **{t: holm({n: rows[n]["across_seeds"]["gr_cvar"][t] for n in names})
               for t in ("p_wilcoxon", "p_t")}}


def markdown(rows: dict, adjusted: dict | None = None) -> str:
    def cell(x):
        return f"{x['value']:.1f} [{x['ci95'][0]:.1f}, {x['ci95'][1]:.1f}]" if x else "–"

    lines = ["GR over GAIL, %: pooled over seeds with an episode bootstrap, and the mean of the "
             "per-seed figures with a Student-t 95% interval over training seeds; one-sided p of GR-CVaR > 0 "
             "over seeds (Wilcoxon signed-rank, t-test)", "",
             "| run | trained on | envs | episodes/seed | seeds | GR-CVaR pooled | GR-CVaR across "
             "seeds | per seed | GR-VaR pooled | GR-VaR across seeds | p Wilcoxon | p t |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        a, p = r["across_seeds"], r["pooled"] or dict.fromkeys(KEYS)
        per = ", ".join(f"{v:+.1f}" for v in r["per_seed"]["gr_cvar"])
        tests = " | ".join(f"{a['gr_cvar'][k]:.3f}" for k in ("p_wilcoxon", "p_t"))
        lines.append(f"| {name} | {', '.join(r['trained_on'])} | {r['num_envs']} | "
                     f"{r['episodes']:,} | {len(r['seeds'])} | {cell(p['gr_cvar'])} | "
                     f"{cell(a['gr_cvar'])} | {per} | {cell(p['gr_var'])} | {cell(a['gr_var'])} | {tests} |")
    if adjusted:
        lines += ["", f"Holm-adjusted one-sided p of GR-CVaR > 0 over {len(adjusted['runs'])} rows:", "",
                  "| run | p Wilcoxon | Holm | p t | Holm |", "| --- | --- | --- | --- | --- |"]
        for n in adjusted["runs"]:
            ps = [f"{rows[n]['across_seeds']['gr_cvar'][t]:.3f} | {adjusted[t][n]:.3f}"
                  for t in ("p_wilcoxon", "p_t")]
            lines.append(f"| {n} | {' | '.join(ps)} |")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class Args:
    results: str = option("experiments/results", "the folder of reproduce.py's results")
    out: str = option("experiments/results/across-seeds", "the report's path, less .json/.md")
    join: str = option("", "groups of results to pool, a+b,c+d")
    holm: str = option("", "the rows to Holm-adjust together, comma-separated")


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python experiments/across_seeds.py", Args))
        return 0
    try:
        args = dataclasses.asdict(parse(Args, argv))
        tables = {n: a for f in sorted(Path(args["results"]).glob("*/table.json"))
                  if len((t := json.loads(f.read_text())).get("seeds", [])) >= 2
                  for n, a in arm_tables(f.parent.name, t).items()}
        if not tables:
            raise ValueError(f"no table.json with two or more seeds under {args['results']}")
        rows = {name: summarize(t) for name, t in tables.items()}
        for group in filter(None, args["join"].split(",")):
            rows[group] = join(tables, group.split("+"))
        adjusted = holm_rows(rows, args["holm"].split(",")) if args["holm"] else None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args["out"])
    command = " ".join(["python experiments/across_seeds.py", *argv])
    record = {k: v for k, v in provenance.record(command).items() if k in ("commit", "date", "command")}
    out.with_suffix(".json").write_text(json.dumps({**record, "runs": rows,
                                                    **({"holm": adjusted} if adjusted else {})}, indent=2))
    out.with_suffix(".md").write_text(markdown(rows, adjusted))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
