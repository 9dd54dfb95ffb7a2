"""The paper's Figure 1 (histograms of trajectory cost with an inset on the tail) and Figure 3
(mean trajectory cost over training iterations) from arrays of returns, to PNGs. Needs
matplotlib (`pip install -e '.[plots]'`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def tail_cut(costs: np.ndarray) -> tuple[float, str]:
    """Where Figure 1's inset starts: mean + 2σ of all episodes' costs, as in the paper, unless
    fewer than 1 % of them lie beyond it, then at their worst 1 %. A cost bounded above
    (Walker2d's returns stay above about 0) with a long lower tail can leave no episode past
    mean + 2σ at all."""
    cut = costs.mean() + 2 * costs.std()
    if (costs >= cut).mean() >= 0.01:
        return float(cut), "tail beyond mean + 2σ"
    return float(np.quantile(costs, 0.99)), "worst 1 % (none beyond mean + 2σ)"


def histogram(path: str | Path, rets: dict[str, np.ndarray], title: str | None = None) -> None:
    """Figure 1: each agent's trajectory-cost (−return) histogram, with an inset on the tail
    (`tail_cut` of all agents' episodes together). rets: agent name → its episodes' returns."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    costs = {k: -np.asarray(v) for k, v in rets.items()}
    every = np.concatenate(list(costs.values()))
    bins = np.linspace(every.min(), every.max(), 60)
    for name, c in costs.items():
        ax.hist(c, bins=bins, alpha=0.45, label=name)
    ax.set(xlabel="trajectory cost (−return)", ylabel="episodes", title=title)
    ax.legend(loc="upper left")
    cut, inset_title = tail_cut(every)
    inset = ax.inset_axes([0.55, 0.45, 0.42, 0.5])
    # bins of their own: the tail can lie inside one of the main histogram's
    tail = np.linspace(cut, every.max(), 30)
    for name, c in costs.items():
        inset.hist(c[c >= cut], bins=tail, alpha=0.6, label=name)
    inset.set_title(inset_title, fontsize=8)
    inset.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(path: str | Path, curves: dict[str, list[np.ndarray]], title: str | None = None,
                smooth: int = 21) -> None:
    """Figure 3: per agent, the mean over its runs (seeds) of the mean true trajectory cost
    (−return) at each iteration, raw and as a moving average of `smooth` iterations; the runs
    are cut to the shortest. curves: agent name → one array of training returns per run."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, runs in curves.items():
        c = -np.mean(np.array([np.asarray(r)[:min(map(len, runs))] for r in runs]), axis=0)
        line, = ax.plot(np.arange(1, len(c) + 1), c, alpha=0.3, label=name)
        if len(c) >= smooth:
            ma = np.convolve(c, np.ones(smooth) / smooth, mode="valid")
            start = 1 + smooth // 2
            ax.plot(np.arange(start, start + len(ma)), ma, color=line.get_color(),
                    label=f"{name} (MA {smooth})")
    ax.set(xlabel="iteration", ylabel="mean trajectory cost (−return), mean over seeds", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
