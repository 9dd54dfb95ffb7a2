"""rail_jax.plot: curves of runs and sweeps from their metrics.jsonl to a PNG."""

import json

import numpy as np
import pytest

from rail_jax import plot
from rail_jax.options import ConfigError

PNG = b"\x89PNG\r\n\x1a\n"


def _run(path, returns, nus, cfg=None):
    path.mkdir(parents=True)
    rows = [{"iteration": i + 1, "train/return_mean": r, "train/true_cost_cvar": -r / 2,
             "train/nu": n} for i, (r, n) in enumerate(zip(returns, nus, strict=True))]
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if cfg is not None:
        (path / "config.json").write_text(json.dumps(cfg))
    return path


def test_moving_average_matches_a_direct_mean_of_the_finite_values():
    y = np.array([1.0, np.nan, 3.0, 4.0, np.nan, np.nan, np.nan, 10.0])
    want = []
    for i in range(len(y)):
        w = y[max(0, i - 2):i + 1]
        w = w[np.isfinite(w)]
        want.append(w.mean() if len(w) else np.nan)
    np.testing.assert_allclose(plot.moving_average(y, 3), want)
    assert plot.moving_average(y, 1) is y


def test_a_run_and_a_sweep_draw_one_png(tmp_path, capsys):
    run = _run(tmp_path / "gail", [1.0, float("nan"), 3.0], [0.0, -0.1, -0.2])
    sweep = tmp_path / "sweep"
    for i, lam in enumerate((0.0, 0.5)):
        _run(sweep / f"member-{i:02d}", [2.0, 4.0], [0.0, -0.5],
             {"lambda_cvar": lam, "seed": 7})
    c = plot.curves(sweep)
    assert list(c) == ["sweep λ=0.0 seed=7", "sweep λ=0.5 seed=7"]
    np.testing.assert_array_equal(c["sweep λ=0.5 seed=7"]["train/nu"], [0.0, -0.5])
    r = plot.curves(run)["gail"]
    np.testing.assert_array_equal(r["iteration"], [1, 2, 3])
    assert np.isnan(r["train/return_mean"][1])

    out = tmp_path / "figs" / "both.png"
    assert plot.main([str(run), str(sweep), f"out={out}", "smooth=2"]) == 0
    assert out.read_bytes().startswith(PNG) and "3 curves" in capsys.readouterr().out
    assert plot.main([str(run)]) == 0  # one run: its own curves.png
    assert (run / "curves.png").read_bytes().startswith(PNG)


@pytest.mark.parametrize("make, args, match", [
    (lambda p: None, [], "at least one run"),
    (lambda p: p.mkdir(), ["{p}"], "no metrics.jsonl"),
    (lambda p: (p.mkdir(), (p / "metrics.jsonl").write_text("")), ["{p}"], "no iteration logged"),
    (lambda p: None, ["{p}", "smooth=0"], "smooth"),
    (lambda p: None, ["{p}", "colour=red"], "colour"),
])
def test_bad_arguments_exit_2_naming_the_problem(tmp_path, capsys, make, args, match):
    p = tmp_path / "r"
    make(p)
    assert plot.main([a.format(p=p) for a in args]) == 2
    assert match in capsys.readouterr().err
    with pytest.raises(ConfigError, match="no metrics"):
        plot.curves(tmp_path)
