"""Training curves of runs and sweeps to a PNG: mean return, CVaR_α of the true cost, and ν.

    python -m rail_jax.plot RUN [RUN ...] [out=FILE.png] [smooth=10]

A RUN is a run directory of rail_jax.train (its metrics.jsonl) or of rail_jax.sweep (one curve
per member-NN/), named in the legend by its directory and, for a sweep's members, by λ_CVaR and
seed. The training return is the mean over the episodes that ended in each iteration's batch:
an iteration in which none ended draws no point. Needs matplotlib (`pip install -e '.[plots]'`).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from rail_jax.options import ConfigError, at_least, help_text, option, parse, wants_help
from rail_jax.rundir import exit_code

# (metrics.jsonl key, axis label), one panel each
PANELS = (("train/return_mean", "mean true return"),
          ("train/true_cost_cvar", "CVaR_α of the true cost"),
          ("train/nu", "ν"))


@dataclasses.dataclass(frozen=True)
class Args:
    out: str | None = option(None, "the PNG; none: RUN/curves.png for one RUN, else curves.png")
    smooth: int = option(1, "moving average over this many iterations (1: none)", check=at_least(1))


def curves(run: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """label -> {"iteration": [...], key: [...] for each panel's key} of a run directory, or of
    each member of a sweep directory. ConfigError if it holds no metrics."""
    run = Path(run)
    if (run / "metrics.jsonl").is_file():
        members = {run.name: run / "metrics.jsonl"}
    else:
        files = sorted(run.glob("member-*/metrics.jsonl"))
        if not files:
            raise ConfigError(f"{run}: no metrics.jsonl, neither a run's nor a sweep's members'")
        members = {f"{run.name} {_member_label(f.parent)}": f for f in files}
    out = {}
    for label, path in members.items():
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        if not rows:
            raise ConfigError(f"{path}: no iteration logged yet")
        out[label] = {k: np.array([r.get(k, np.nan) for r in rows], float)
                      for k in ("iteration", *(key for key, _ in PANELS))}
    return out


def _member_label(member_dir: Path) -> str:
    try:
        cfg = json.loads((member_dir / "config.json").read_text())
        return f"λ={cfg['lambda_cvar']} seed={cfg['seed']}"
    except (OSError, ValueError, KeyError):
        return member_dir.name


def moving_average(y: np.ndarray, k: int) -> np.ndarray:
    """Mean of the finite values among the last k (fewer at the start); NaN where none is."""
    if k == 1:
        return y
    finite = np.isfinite(y)
    c = np.concatenate([[0.0], np.cumsum(np.where(finite, y, 0.0))])
    n = np.concatenate([[0], np.cumsum(finite)])
    i = np.arange(1, len(y) + 1)
    lo = np.maximum(i - k, 0)
    count = n[i] - n[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (c[i] - c[lo]) / count, np.nan)


def draw(runs: dict[str, dict[str, np.ndarray]], path: str | Path, smooth: int = 1) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.4))
    for label, c in runs.items():
        for ax, (key, _) in zip(axes, PANELS, strict=True):
            y = moving_average(c[key], smooth)
            keep = np.isfinite(y)
            ax.plot(c["iteration"][keep], y[keep], label=label, lw=1.2)
    for ax, (_, name) in zip(axes, PANELS, strict=True):
        ax.set(xlabel="iteration", ylabel=name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    if wants_help(argv):
        print(help_text("python -m rail_jax.plot", Args, usage="RUN [RUN ...] [key=value ...]"))
        return 0
    try:
        runs = [a for a in argv if "=" not in a]
        a = parse(Args, [a for a in argv if "=" in a])
        if not runs:
            raise ConfigError("name at least one run or sweep directory (--help)")
        found = {}
        for r in runs:
            found.update(curves(r))
        out = a.out or (Path(runs[0]) / "curves.png" if len(runs) == 1 else "curves.png")
        path = draw(found, out, a.smooth)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ImportError:
        print("error: rail_jax.plot needs matplotlib: pip install -e '.[plots]'", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        return exit_code(e)
    print(f"wrote {path} ({len(found)} curves)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
