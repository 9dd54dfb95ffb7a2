import math

import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import metrics


def reference_var_cvar(z, alpha):
    """Sort-based VaR (the ⌈αN⌉-th smallest) and CVaR as min over ν of H_α, searched over the
    sample points (H_α is convex and piecewise linear with kinks there)."""
    z = np.sort(np.asarray(z, np.float64))
    var = z[math.ceil(round(alpha * len(z), 9)) - 1]
    h = [nu + np.mean(np.maximum(z - nu, 0)) / (1 - alpha) for nu in z]
    return var, min(h)


@pytest.mark.parametrize("n", [10, 50, 57, 1000])
@pytest.mark.parametrize("alpha", [0.9, 0.75, 0.95])
def test_var_cvar_matches_sort_reference(n, alpha):
    rng = np.random.default_rng(n)
    z = rng.standard_t(df=2, size=n) * 10 + rng.pareto(1.5, size=n)
    var, cvar = metrics.var_cvar(z, alpha)
    ref_var, ref_cvar = reference_var_cvar(z, alpha)
    np.testing.assert_allclose(var, ref_var, rtol=1e-12)
    np.testing.assert_allclose(cvar, ref_cvar, rtol=1e-9)


def test_cvar_is_tail_mean_when_alpha_n_whole():
    z = np.random.default_rng(0).lognormal(size=50)
    _, cvar = metrics.var_cvar(z, 0.9)
    np.testing.assert_allclose(cvar, np.sort(z)[-5:].mean(), rtol=1e-12)


def test_var_cvar_jax_and_batched():
    z = np.random.default_rng(1).normal(size=(3, 4, 40))
    var, cvar = metrics.var_cvar(jnp.asarray(z, jnp.float32), 0.9)
    assert var.shape == cvar.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            rv, rc = reference_var_cvar(z[i, j], 0.9)
            np.testing.assert_allclose(var[i, j], rv, rtol=1e-5)
            np.testing.assert_allclose(cvar[i, j], rc, rtol=1e-5)


def test_relative_and_gains_reproduce_paper_reacher_row():
    # Table 2 (Reacher): VaR expert 5.88, GAIL 9.55, RAIL 7.28; Table 3: -62.41, -23.81, 38.61.
    gail = metrics.relative(np.float64(9.55), np.float64(5.88))
    rail = metrics.relative(np.float64(7.28), np.float64(5.88))
    np.testing.assert_allclose([gail, rail], [-62.41, -23.81], atol=0.01)
    np.testing.assert_allclose(metrics.gain_in_reliability(rail, gail), 38.61, atol=0.02)
    # Negative expert risk (Hopper's costs are negative returns): the |.| keeps the sign meaning.
    np.testing.assert_allclose(metrics.relative(-1758.19, -3754.71), -53.17, atol=0.01)
