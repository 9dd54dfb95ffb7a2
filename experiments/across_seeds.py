"""GR-VaR and GR-CVaR across training seeds for every committed reproduction.

    python experiments/across_seeds.py [results=experiments/results] [out=experiments/results/across-seeds]

Each `table.json` pools its seeds and bootstraps episodes, so its intervals hold the luck of
the evaluation episodes but not of training. This reads each table's per-seed GR at its
largest episode count and gives their mean with a Student-t interval over seeds
(`evaluate.across_runs`), beside the pooled figure, as out.json and out.md. It reads the
committed tables only; nothing is rolled out again.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from rail_jax import evaluate, provenance
from rail_jax.config import parse_tool_args

KEYS = ("gr_var", "gr_cvar")


def summarize(table: dict) -> dict:
    many = max((k for k in table if k.startswith("episodes_")), key=lambda k: int(k[9:]))
    t = table[many]
    per = {k: [r[k]["value"] for r in t["per_seed"].values()] for k in KEYS}
    return {"seeds": table["seeds"], "episodes": int(many[9:]), "num_envs": table["num_envs"],
            "trained_on": sorted({seg["card"] for seg in table["training"]}),
            "pooled": {k: t[k] for k in KEYS}, "per_seed": per,
            "across_seeds": {k: evaluate.across_runs(v) for k, v in per.items()}}


def markdown(rows: dict) -> str:
    def cell(x):
        return f"{x['value']:.1f} [{x['ci95'][0]:.1f}, {x['ci95'][1]:.1f}]"

    lines = ["GR over GAIL, %: pooled over seeds with an episode bootstrap, and the mean of the "
             "per-seed figures with a Student-t 95% interval over training seeds", "",
             "| run | trained on | envs | episodes/seed | seeds | GR-CVaR pooled | GR-CVaR across "
             "seeds | per seed | GR-VaR pooled | GR-VaR across seeds |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        a, p = r["across_seeds"], r["pooled"]
        per = ", ".join(f"{v:+.1f}" for v in r["per_seed"]["gr_cvar"])
        lines.append(f"| {name} | {', '.join(r['trained_on'])} | {r['num_envs']} | "
                     f"{r['episodes']:,} | {len(r['seeds'])} | {cell(p['gr_cvar'])} | "
                     f"{cell(a['gr_cvar'])} | {per} | {cell(p['gr_var'])} | {cell(a['gr_var'])} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    try:
        args = parse_tool_args(argv, dict(results="experiments/results",
                                          out="experiments/results/across-seeds"))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = {}
    for f in sorted(Path(args["results"]).glob("*/table.json")):
        table = json.loads(f.read_text())
        if len(table.get("seeds", [])) >= 2:
            rows[f.parent.name] = summarize(table)
    if not rows:
        print(f"error: no table.json with two or more seeds under {args['results']}", file=sys.stderr)
        return 2
    out = Path(args["out"])
    command = " ".join(["python experiments/across_seeds.py", *argv])
    record = {k: v for k, v in provenance.record(command).items() if k in ("commit", "date", "command")}
    out.with_suffix(".json").write_text(json.dumps({**record, "runs": rows}, indent=2))
    out.with_suffix(".md").write_text(markdown(rows))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
