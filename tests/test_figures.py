"""rail_jax.figures: where Figure 1's inset starts, and both figures drawn from arrays."""

import numpy as np
import pytest

from rail_jax import figures


def test_tail_cut_is_two_sigma_unless_nothing_lies_beyond():
    normal = np.random.default_rng(0).normal(size=100_000)
    cut, title = figures.tail_cut(normal)
    assert cut == pytest.approx(normal.mean() + 2 * normal.std()) and "2σ" in title
    # Walker2d's shape: most episodes near the bound 0, a long run of falls far below it
    walker = np.concatenate([np.full(6_000, -5_600.0), np.linspace(-2_000.0, 0.0, 4_000)])
    assert (walker >= walker.mean() + 2 * walker.std()).sum() == 0
    cut, title = figures.tail_cut(walker)
    assert cut == pytest.approx(np.quantile(walker, 0.99)) and title.startswith("worst 1 %")
    assert (walker >= cut).sum() == 100


def test_figures_write_pngs_and_convergence_cuts_runs_to_the_shortest(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    figures.histogram(tmp_path / "h.png", {"expert": rng.normal(10, 1, 500),
                                           "gail": rng.normal(8, 3, 500)}, title="t")
    drawn = []
    import matplotlib.axes
    real = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, x, y, **kw: drawn.append((np.asarray(x), np.asarray(y)))
                        or real(self, x, y, **kw))
    figures.convergence(tmp_path / "c.png", {"GAIL": [np.arange(30.0), np.arange(25.0) + 2]})
    (x, y), (xm, ym) = drawn
    assert np.array_equal(x, np.arange(1, 26)) and np.allclose(y, -(np.arange(25.0) + 1))
    assert np.array_equal(xm, np.arange(11, 16)) and np.allclose(ym, -(np.arange(10.0, 15.0) + 1))
    assert all((tmp_path / f).stat().st_size > 0 for f in ("h.png", "c.png"))
