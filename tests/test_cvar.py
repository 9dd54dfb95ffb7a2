import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import cvar, metrics


def test_discounted_cost_is_eq6():
    c = np.random.default_rng(0).normal(size=(5, 3))
    mask = np.array([[1, 1, 1], [1, 1, 0], [1, 1, 0], [1, 0, 0], [1, 0, 0]], bool)
    r = cvar.discounted_cost(jnp.asarray(c), jnp.asarray(mask), 0.9)
    ref = [sum(0.9**t * c[t, j] for t in range(5) if mask[t, j]) for j in range(3)]
    np.testing.assert_allclose(r, ref, rtol=1e-6)


def test_nu_gradient_is_derivative_of_h_alpha():
    costs = jnp.asarray(np.random.default_rng(1).normal(size=200), jnp.float32)
    for nu in (-1.0, 0.3, 1.5):
        auto = jax.grad(cvar.h_alpha, argnums=1)(costs, jnp.float32(nu), 0.9)
        np.testing.assert_allclose(cvar.nu_gradient(costs, nu, 0.9), auto, rtol=1e-6)


def test_nu_descent_moves_to_the_alpha_quantile():
    costs = jnp.asarray(np.random.default_rng(2).normal(size=1000) * 3, jnp.float32)
    var, cvar_ = metrics.var_cvar(costs, 0.9)
    for scale in (False, True):
        nu = jnp.float32(-5.0)
        for _ in range(3000):
            nu = cvar.nu_step(nu, costs, 0.9, 0.5, lr=0.01, scale_by_lambda=scale)
        assert abs(float(nu) - float(var)) < 0.15
        np.testing.assert_allclose(cvar.h_alpha(costs, nu, 0.9), cvar_, rtol=1e-2)
    # Gradient descent, not ascent: from below the quantile ν rises, from above it falls.
    assert cvar.nu_step(var - 1, costs, 0.9, 1.0, 0.01, False) > var - 1
    assert cvar.nu_step(var + 1, costs, 0.9, 1.0, 0.01, False) < var + 1


def test_policy_weights_are_eq_a2():
    costs, nu = jnp.array([-3.0, 1.0, 2.5]), 0.5
    np.testing.assert_allclose(cvar.policy_weights(costs, nu, 0.9, 0.25),
                               [0.0, 0.25 / 0.1 * 0.5, 0.25 / 0.1 * 2.0], rtol=1e-6)


def test_disc_objective_gradients():
    # Step costs c_t = w·x_t: the exact gradient is E[1(R ≥ ν) Σ_t γ^t x_t]/(1−α).
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=(6, 40)), jnp.float32)
    mask = jnp.asarray(np.arange(6)[:, None] < rng.integers(1, 7, size=40)[None], bool)
    gamma, alpha, nu = 0.9, 0.8, 0.1
    disc = gamma ** np.arange(6)[:, None]

    def grad(mode):
        return jax.grad(lambda w: cvar.disc_objective(w * x, mask, nu, alpha, gamma, mode))(1.0)

    r = np.sum(np.where(mask, x, 0) * disc, 0)
    np.testing.assert_allclose(grad("exact"), np.mean((r >= nu) * r) / (1 - alpha), rtol=1e-5)
    length = mask.sum(0)
    mean_x = np.where(mask, x, 0).sum(0) / length
    paper = np.mean((r >= nu) * (1 - gamma**length) / (1 - gamma) * mean_x) / (1 - alpha)
    np.testing.assert_allclose(grad("paper"), paper, rtol=1e-5)
    # With the same per-step gradient at every step the paper's approximation is exact.
    const = jnp.broadcast_to(x[:1], x.shape)
    g = [jax.grad(lambda w, m=m: cvar.disc_objective(w * const, mask, nu, alpha, gamma, m))(1.0)
         for m in ("exact", "paper")]
    np.testing.assert_allclose(g[0], g[1], rtol=1e-5)
