"""When in training RAIL's cost tail falls below GAIL's, from a sweep's own rollouts.

    python experiments/training_tails.py work=runs/reproduce-NAME [window=50]
        [out=experiments/results/NAME/training-tails]

The evaluation tables score the final policies only. This reads each member's metrics.jsonl:
`train/true_cost_cvar` is CVaR_α of the true cost (−return) over that iteration's episodes (the
stochastic training rollouts, num_envs of them) and `train/return_mean` their mean return. In
consecutive windows of `window` iterations, ending at the last, it averages both per member and
pairs each seed's GAIL (λ_CVaR = 0) with its RAIL: the mean over seeds of GAIL's CVaR minus
RAIL's with a Student-t interval over seeds (`report.across_runs`; > 0 where RAIL's tail is
lighter), and in how many seeds RAIL's tail is lighter, heavier, and its return higher, with
a two-sided sign test. Writes out.json and out.md.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from rail_jax import provenance, report
from rail_jax.options import at_least, help_text, option, parse, wants_help

KEYS = {"cvar": "train/true_cost_cvar", "return": "train/return_mean"}


def load(work: Path) -> dict:
    """{"gail"|"rail": {seed: {key: per-iteration array}}}, cut to the shortest member."""
    members = json.loads((work / "sweep.json").read_text())["members"]
    logs = [[json.loads(x) for x in open(work / f"member-{i:02d}" / "metrics.jsonl")]
            for i in range(len(members))]
    n = min(map(len, logs))
    out = {"gail": {}, "rail": {}}
    for m, rows in zip(members, logs, strict=True):
        name = "gail" if m["lambda_cvar"] == 0.0 else "rail"
        out[name][m["seed"]] = {k: np.array([r[v] for r in rows[:n]]) for k, v in KEYS.items()}
    if not out["gail"] or sorted(out["gail"]) != sorted(out["rail"]):
        raise ValueError(f"{work}: needs a GAIL and a RAIL member for every seed")
    return out


def sign_test(d: np.ndarray) -> float | None:
    """Two-sided sign test of d > 0 against d < 0; ties (GAIL and RAIL of a seed are the same
    run until the CVaR weights first act) are left out, and with nothing else there is none."""
    wins, losses = int((d > 0).sum()), int((d < 0).sum())
    return float(stats.binomtest(wins, wins + losses).pvalue) if wins + losses else None


def windows(runs: dict, window: int) -> list[dict]:
    seeds = sorted(runs["gail"])
    n = len(runs["gail"][seeds[0]]["cvar"])
    rows = []
    for end in range(n % window + window, n + 1, window):
        sl = slice(end - window, end)
        mean = {a: {k: np.array([runs[a][s][k][sl].mean() for s in seeds]) for k in KEYS}
                for a in ("gail", "rail")}
        lighter = mean["gail"]["cvar"] - mean["rail"]["cvar"]
        higher = mean["rail"]["return"] - mean["gail"]["return"]
        rows.append({"first": end - window + 1, "last": end,
                     **{a: {k: float(v.mean()) for k, v in mean[a].items()} for a in mean},
                     "cvar_gail_minus_rail": report.across_runs(lighter),
                     "rail_lighter_tail": int((lighter > 0).sum()),
                     "rail_heavier_tail": int((lighter < 0).sum()),
                     "rail_higher_return": int((higher > 0).sum()), "seeds": len(seeds),
                     "sign_test_p": sign_test(lighter)})
    return rows


def markdown(rows: list[dict]) -> str:
    lines = ["Training-batch CVaR_0.9 of the true cost and mean return, each seed averaged over the "
             "window, then over seeds; GAIL − RAIL with a t-interval over seeds (> 0: RAIL's tail "
             "lighter)", "",
             "| iterations | CVaR GAIL | CVaR RAIL | GAIL − RAIL | RAIL lighter / heavier | sign test p | "
             "return GAIL | return RAIL | RAIL higher |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        d, p = r["cvar_gail_minus_rail"], r["sign_test_p"]
        lines.append(f"| {r['first']}–{r['last']} | {r['gail']['cvar']:.2f} | "
                     f"{r['rail']['cvar']:.2f} | {d['value']:+.2f} [{d['ci95'][0]:+.2f}, "
                     f"{d['ci95'][1]:+.2f}] | {r['rail_lighter_tail']} / {r['rail_heavier_tail']} "
                     f"of {r['seeds']} | {'' if p is None else f'{p:.3f}'} | "
                     f"{r['gail']['return']:.2f} | "
                     f"{r['rail']['return']:.2f} | {r['rail_higher_return']} of {r['seeds']} |")
    return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class Args:
    work: str | None = option(None, "a sweep's work directory", required=True)
    out: str | None = option(None, "the report's path, less .json/.md", required=True)
    window: int = option(50, "iterations of each window", check=at_least(1))


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python experiments/training_tails.py", Args))
        return 0
    try:
        args = dataclasses.asdict(parse(Args, argv))
        window = args["window"]
        runs = load(Path(args["work"]))
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows = windows(runs, window)
    out = Path(args["out"])
    command = " ".join(["python experiments/training_tails.py", *argv])
    record = {k: v for k, v in provenance.record(command).items() if k in ("commit", "date", "command")}
    out.with_suffix(".json").write_text(json.dumps({**record, "window": window, "windows": rows},
                                                   indent=2))
    out.with_suffix(".md").write_text(markdown(rows))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
