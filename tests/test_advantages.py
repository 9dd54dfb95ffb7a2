import numpy as np

from rail_jax import advantages


def reference_gae(r, v, boot, term, mask, gamma, lam):
    t_len, b = r.shape
    adv = np.zeros_like(r)
    for j in range(b):
        last = 0.0
        for t in reversed(range(t_len)):
            if not mask[t, j]:
                last = 0.0
                continue
            nxt = 0.0 if term[t, j] else (boot[j] if t == t_len - 1 else v[t + 1, j])
            delta = r[t, j] + gamma * nxt - v[t, j]
            last = delta + (0.0 if term[t, j] else gamma * lam * last)
            adv[t, j] = last
    return adv


def test_gae_matches_python_loop_with_terminations():
    rng = np.random.default_rng(0)
    t_len, b = 30, 16
    lengths = rng.integers(1, t_len + 1, size=b)
    mask = np.arange(t_len)[:, None] < lengths[None, :]
    # Episodes that stop before the horizon terminated; the others were cut by it.
    term = np.zeros((t_len, b), bool)
    for j, n in enumerate(lengths):
        if n < t_len or j % 3 == 0:
            term[n - 1, j] = True
    r, v, boot = rng.normal(size=(t_len, b)), rng.normal(size=(t_len, b)), rng.normal(size=b)
    r[~mask] = 1e6  # garbage after the end must not leak
    adv, targets = advantages.gae(r, v, boot, term, mask, 0.99, 0.95)
    ref = reference_gae(r, v, boot, term, mask, 0.99, 0.95)
    np.testing.assert_allclose(adv, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, np.where(mask, ref + v, 0), rtol=1e-5, atol=1e-5)


def test_standardize_over_valid_entries():
    x = np.array([[1.0, 2.0], [3.0, 100.0]])
    mask = np.array([[True, True], [True, False]])
    s = np.asarray(advantages.standardize(x, mask))
    assert s[1, 1] == 0
    np.testing.assert_allclose(s[mask].mean(), 0, atol=1e-6)
    np.testing.assert_allclose(s[mask].std(), 1, atol=1e-5)
