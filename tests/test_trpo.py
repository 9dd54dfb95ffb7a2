import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from rail_jax import networks, trpo


def test_conjugate_gradient_matches_dense_solve():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(12, 12)))
    a = jnp.asarray(q @ np.diag(np.linspace(1.0, 5.0, 12)) @ q.T, jnp.float32)
    b = jnp.asarray(rng.normal(size=12), jnp.float32)
    x = trpo.conjugate_gradient(lambda v: a @ v, b, iters=12)
    np.testing.assert_allclose(x, jnp.linalg.solve(a, b), rtol=1e-4, atol=1e-4)
    # Ten iterations (our default) already get close on a well-conditioned system.
    x10 = trpo.conjugate_gradient(lambda v: a @ v, b, iters=10)
    assert float(jnp.linalg.norm(a @ x10 - b)) < 1e-2 * float(jnp.linalg.norm(b))


def _tiny_policy():
    net = networks.make_policy(3, 2, (4,), "network")
    params = net.init(jax.random.PRNGKey(0))
    theta, unravel = ravel_pytree(params)
    obs = jax.random.normal(jax.random.PRNGKey(1), (16, 3))
    norm = type("Norm", (), {"mean": jnp.zeros(3), "std": jnp.ones(3)})()
    old_mean, old_log_std = net.apply(norm, params, obs)

    def kl(t):
        mean, log_std = net.apply(norm, unravel(t), obs)
        return jnp.mean(networks.gaussian_kl(old_mean, old_log_std, mean, log_std))

    return theta, kl


def test_fisher_vector_product_matches_hessian_of_kl():
    theta, kl = _tiny_policy()
    hessian = jax.hessian(kl)(theta)
    fvp = trpo.fisher_vector_product(kl, theta, damping=0.1)
    for seed in range(3):
        v = jax.random.normal(jax.random.PRNGKey(seed), theta.shape)
        np.testing.assert_allclose(fvp(v), hessian @ v + 0.1 * v, rtol=1e-4, atol=1e-6)


def test_line_search_keeps_old_parameters_when_nothing_is_acceptable():
    theta = jnp.array([1.0, -2.0])
    surrogate = lambda t: -jnp.sum(t**2)  # noqa: E731
    kl = lambda t: jnp.sum((t - theta) ** 2)  # noqa: E731
    uphill = theta  # moving along +theta makes the surrogate worse at every step size
    new, info = trpo.line_search(surrogate, kl, theta, uphill, max_kl=1.0, max_backtracks=10)
    assert not bool(info.accepted) and int(info.backtracks) == 10
    np.testing.assert_array_equal(new, theta)
    # A good direction whose full step breaks the KL bound is shrunk until it holds.
    new, info = trpo.line_search(surrogate, kl, theta, -theta, max_kl=0.1, max_backtracks=10)
    assert bool(info.accepted) and float(kl(new)) <= 0.1 and float(info.improvement) > 0
    np.testing.assert_allclose(new, theta * (1 - 0.5 ** int(info.backtracks - 1)), rtol=1e-6)


def test_trpo_step_lands_on_the_kl_boundary():
    theta, kl = _tiny_policy()
    direction = jax.random.normal(jax.random.PRNGKey(5), theta.shape)
    surrogate = lambda t: jnp.vdot(direction, t)  # noqa: E731
    new, info = trpo.trpo_step(surrogate, kl, theta, max_kl=0.01, damping=0.1, cg_iters=10,
                               max_backtracks=10)
    assert bool(info.accepted) and float(info.improvement) > 0
    # The natural-gradient step is scaled to the boundary of the quadratic model of the KL.
    assert int(info.backtracks) <= 2 and 0.002 < float(info.kl) <= 0.01


def test_policy_log_std_starts_where_asked_in_both_parameterizations():
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 3))
    norm = type("Norm", (), {"mean": jnp.zeros(3), "std": jnp.ones(3)})()
    for std in ("param", "network"):
        base, shifted = (networks.make_policy(3, 2, (4,), std, log_std_init=v) for v in (0.0, -1.5))
        params = base.init(jax.random.PRNGKey(0))
        mean0, log_std0 = base.apply(norm, params, obs)
        if std == "param":
            params1 = shifted.init(jax.random.PRNGKey(0))
            np.testing.assert_array_equal(params1["log_std"], -1.5)
            np.testing.assert_array_equal(params1["mlp"]["params"]["hidden_0"]["kernel"],
                                          params["mlp"]["params"]["hidden_0"]["kernel"])
        else:
            params1 = params  # the same weights: the start moves by the offset alone
        mean1, log_std1 = shifted.apply(norm, params1, obs)
        np.testing.assert_array_equal(mean1, mean0)
        np.testing.assert_allclose(log_std1, log_std0 - 1.5, rtol=0, atol=1e-6)


def _btlinesearch(f, x0, g, dx, accept_ratio, max_steps=10, shrink=0.5):
    """openai/imitation's rule (policyopt/optim.py), in plain Python for maximizing f: the
    first t = shrink^k whose gain is at least accept_ratio of the linear prediction t·g·dx."""
    t = 1.0
    for _ in range(max_steps):
        if f(x0 + t * dx) - f(x0) >= accept_ratio * t * g * dx and f(x0 + t * dx) > f(x0):
            return t
        t *= shrink
    return None


def test_line_search_wants_the_share_of_the_predicted_gain_the_reference_does():
    theta, full_step = jnp.array([0.0]), jnp.array([4.0])
    surrogate = lambda t: -jnp.sum((t - 1.0) ** 2)  # noqa: E731  the full step overshoots
    kl = lambda t: jnp.zeros(())  # noqa: E731
    expected = float(jnp.vdot(jax.grad(surrogate)(theta), full_step))  # 8
    for ratio in (0.0, 0.1, 0.6, 0.9):
        new, info = trpo.line_search(surrogate, kl, theta, full_step, max_kl=1.0,
                                     max_backtracks=10, accept_ratio=ratio, expected=expected)
        t = _btlinesearch(lambda x: -(x - 1.0) ** 2, 0.0, 2.0, 4.0, ratio)
        assert bool(info.accepted)
        np.testing.assert_allclose(new, [4.0 * t], rtol=1e-6)
    # 0.6 asks more than a quarter step gives (1 of a predicted 2): an eighth is taken
    assert _btlinesearch(lambda x: -(x - 1.0) ** 2, 0.0, 2.0, 4.0, 0.6) == 0.125


def test_a_kl_wall_above_max_kl_takes_the_full_step_the_quadratic_model_underrates():
    theta = jnp.zeros(3)
    direction = jnp.array([1.0, -2.0, 0.5])
    surrogate = lambda t: jnp.vdot(direction, t)  # noqa: E731
    # Hessian 2·I at θ, so the step is scaled by the quadratic part alone; the quartic part
    # makes the full step's KL 0.014, above max_kl = 0.01 and below 2·max_kl
    kl = lambda t: jnp.sum((t - theta) ** 2) + 50.0 * jnp.sum((t - theta) ** 2) ** 2  # noqa: E731
    args = dict(max_kl=0.01, damping=0.1, cg_iters=10, max_backtracks=10)
    _, paper = trpo.trpo_step(surrogate, kl, theta, **args)
    _, wall2 = trpo.trpo_step(surrogate, kl, theta, kl_wall=2.0, **args)
    assert int(paper.backtracks) == 2 and float(paper.kl) < 0.01 / 3
    assert int(wall2.backtracks) == 1 and 0.01 < float(wall2.kl) < 0.02
    np.testing.assert_allclose(float(wall2.kl), 0.01 / 1.05 + 50 * (0.01 / 1.05) ** 2, rtol=1e-4)
