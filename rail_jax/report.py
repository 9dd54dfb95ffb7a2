"""Tail-risk figures of agents' true returns (paper §5) with bootstrap confidence intervals:
mean and std of the return, VaR_α and CVaR_α of the trajectory cost (−return), relative
VaR/CVaR against the expert (eqs. 12–13) and GR-VaR / GR-CVaR of one agent over another
(eqs. 14–15); `python -m rail_jax.evaluate` rolls agents out and reports them.
"""

from __future__ import annotations

import hashlib

import numpy as np
import scipy.stats

from rail_jax import metrics


def replicates(returns: np.ndarray, alpha: float, idx: np.ndarray) -> dict:
    """Point estimates (index 0) and bootstrap replicates (rows of idx) of mean, VaR_α, CVaR_α."""
    sample = returns[np.concatenate([np.arange(len(returns))[None], idx])]
    var, cvar = metrics.var_cvar(-sample, alpha)
    return {"mean_return": sample.mean(1), "std_return": sample.std(1), "var": var, "cvar": cvar}


def _with_ci(x: np.ndarray) -> dict:
    lo, hi = np.percentile(x[1:], [2.5, 97.5])
    return {"value": float(x[0]), "ci95": [float(lo), float(hi)]}


# The last report's first agent: reproduce.py's per-seed tables set each seed's 10,000 episodes
# against the same expert episodes, 400,000 for forty seeds, whose 2,000 resamples took 35 s a
# seed on the 2-core CPU: over 20 minutes a table, which cut off three device calls.
_FIRST: dict = {}


def _first_replicates(r: np.ndarray, alpha: float, n_boot: int, seed: int,
                      rng: np.random.Generator) -> dict:
    """replicates() of a report's first, unpaired agent on draws from the fresh `rng`, which it
    leaves where those draws left it: the same as drawing them, without the draws and the sorts
    where the previous report's first agent had the same returns."""
    a = np.ascontiguousarray(r)
    key = (hashlib.sha256(a.tobytes()).hexdigest(), a.dtype.str, a.shape, float(alpha), n_boot, seed)
    if key not in _FIRST:
        rep = replicates(a, alpha, rng.integers(0, len(a), (n_boot, len(a))))
        _FIRST.clear()
        _FIRST[key] = (rep, rng.bit_generator.state)
    rep, state = _FIRST[key]
    rng.bit_generator.state = state
    return dict(rep)


def report(agents: dict[str, np.ndarray], alpha: float = 0.9, n_boot: int = 2000, seed: int = 0,
           paired: tuple[str, ...] = ()):
    """Metrics for each agent's returns; relative risk needs 'expert', GR needs 'gail' and 'run'.
    The agents named in `paired` rolled out on the same random numbers, episode i of one with
    episode i of another, so their episodes are resampled together: GR's interval then holds
    only the policies' difference (zero for two equal policies), not the episodes' luck."""
    rng = np.random.default_rng(seed)
    group = {name: "paired" if name in paired else name for name in agents}
    draws, reps = {}, {}
    for i, (name, r) in enumerate(agents.items()):
        if i == 0 and group[name] == name:
            reps[name] = _first_replicates(r, alpha, n_boot, seed, rng)
        elif group[name] not in draws:
            draws[group[name]] = rng.integers(0, len(r), (n_boot, len(r)))
        elif draws[group[name]].shape[1] != len(r):
            raise ValueError(f"paired agents need equal episode counts; {name} has {len(r)}")
    reps.update({name: replicates(r, alpha, draws[group[name]]) for name, r in agents.items()
                 if name not in reps})
    out = {name: {k: _with_ci(v) for k, v in rep.items()} for name, rep in reps.items()}
    if "expert" in reps:
        for name in (n for n in reps if n != "expert"):
            for k in ("var", "cvar"):
                rel = metrics.relative(reps[name][k], reps["expert"][k])
                out[name][f"rel_{k}"] = _with_ci(rel)
                reps[name][f"rel_{k}"] = rel
        if "gail" in reps and "run" in reps:
            out["gr_var"] = _with_ci(metrics.gain_in_reliability(reps["run"]["rel_var"],
                                                                 reps["gail"]["rel_var"]))
            out["gr_cvar"] = _with_ci(metrics.gain_in_reliability(reps["run"]["rel_cvar"],
                                                                  reps["gail"]["rel_cvar"]))
    return out


def across_runs(values) -> dict:
    """Mean of one figure over training runs (seeds) with a Student-t 95% interval.

    The bootstrap intervals of `report` resample episodes of fixed policies, so they leave out
    how much the policy itself changes from one training seed to the next, which for GR is
    the larger spread. This one holds it, and with three seeds it is wide (t = 4.30 for two
    degrees of freedom), as it should be. `positive` counts the runs above zero.

    `p_wilcoxon` and `p_t` test the one-sided hypothesis that the figure is above zero (for
    GR: RAIL's tail lighter than GAIL's) with the signed-rank and the one-sample t-test: a
    pre-registered batch of seeds names one of them as its test. Wilcoxon's drops zero runs
    and, with none left, gives 1; t, with no spread, gives 0 above zero and 1 otherwise.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or len(x) < 2:
        raise ValueError(f"across_runs needs a 1-D array of at least 2 runs, got shape {x.shape}")
    half = scipy.stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    nonzero = x[x != 0]
    p_w = scipy.stats.wilcoxon(nonzero, alternative="greater").pvalue if len(nonzero) else 1.0
    # runs that all agree have no spread for t to scale by: the sign alone decides
    p_t = (scipy.stats.ttest_1samp(x, 0.0, alternative="greater").pvalue if x.std() > 0
           else float(x[0] <= 0))
    return {"value": float(x.mean()), "ci95": [float(x.mean() - half), float(x.mean() + half)],
            "std": float(x.std(ddof=1)), "runs": len(x), "positive": int((x > 0).sum()),
            "p_wilcoxon": float(p_w), "p_t": float(p_t)}


def holm(ps: dict[str, float]) -> dict[str, float]:
    """Holm's step-down adjusted p-values: a hypothesis's is the smallest level at which Holm's
    procedure (reject the k-th smallest p while it is at most level / (m − k + 1)) rejects it,
    which bounds the chance of any false rejection among the m by that level."""
    adjusted, running = {}, 0.0
    for k, name in enumerate(sorted(ps, key=ps.get)):
        running = max(running, min(1.0, (len(ps) - k) * ps[name]))
        adjusted[name] = running
    return adjusted


# what may differ between result tables of one experiment trained again on other seeds
PER_RUN = ("seed", "out", "resume")


def same_experiment(table: dict) -> dict:
    """What two `experiments/reproduce.py` tables of one experiment share: the config but for
    the seed and paths, the largest episode count and the evaluated iterations."""
    many = max(int(k[9:]) for k in table if k.startswith("episodes_"))
    config = {k: v for k, v in table["config"].items() if k not in PER_RUN}
    # tables from before `last=K` were evaluated on their last checkpoint alone
    return {"config": config, "episodes": many,
            "evaluated_iterations": table.get("evaluated_iterations") or [table["iterations"]]}


def table(rep: dict) -> str:
    keys = ("mean_return", "std_return", "var", "cvar", "rel_var", "rel_cvar")
    lines = ["agent    " + "".join(f"{k:>28}" for k in keys)]
    for name, m in rep.items():
        if isinstance(m, dict) and "mean_return" in m:
            cells = [f"{m[k]['value']:.2f} [{m[k]['ci95'][0]:.2f}, {m[k]['ci95'][1]:.2f}]"
                     if k in m else "" for k in keys]
            lines.append(f"{name:<9}" + "".join(f"{c:>28}" for c in cells))
    for k in ("gr_var", "gr_cvar"):
        if k in rep:
            lines.append(f"{k}: {rep[k]['value']:.2f} % [{rep[k]['ci95'][0]:.2f}, {rep[k]['ci95'][1]:.2f}]")
    return "\n".join(lines)
