"""RAIL as its authors coded it (github Santara/RAIL adb9eed): ν₀ uniform in [0, 1), their
discriminator term, the `variant=authors` preset, and the metrics that show when the CVaR term
acts."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rail_jax import cvar, expert_data, gail, learner
from rail_jax.config import Config, parse_overrides

EPISODES = Config(env="reacher", num_envs=8, value_steps=1, sampler="episodes", min_total_sa=0,
                  lambda_cvar=0.5)


def test_authors_disc_term_is_their_codes_loss_cvar():
    """Their TransitionClassifier: loss_CVaR = CVaR_weights.mean()·rewards_B.mean(), with
    CVaR_weights np.repeat-ed over each trajectory's steps and rewards_B over the policy's B
    pairs and as many expert pairs; written here with numpy as their code does it."""
    rng = np.random.default_rng(0)
    lengths = rng.integers(5, 40, size=9)
    costs = -rng.uniform(0, 30, size=9)
    nu, alpha, lam, gamma = -12.0, 0.9, 0.5, 0.995
    b = lengths.sum()
    policy_r, expert_r = rng.uniform(0, 3, size=b), rng.uniform(0, 3, size=b)
    w = (lam / (1 - alpha)) * (costs >= nu) * (1 - gamma**lengths) / (1 - gamma)
    reference = np.repeat(w, lengths).mean() * np.concatenate([policy_r, expert_r]).mean()
    ours = cvar.authors_disc_term(jnp.asarray(costs), jnp.asarray(lengths, jnp.float32),
                                  jnp.asarray(lengths, jnp.float32), nu, alpha, lam, gamma,
                                  0.5 * (policy_r.mean() + expert_r.mean()))
    assert float(ours) == pytest.approx(reference, rel=1e-5)
    # its weights are constants: no gradient reaches D through R
    grad = jax.grad(lambda c: cvar.authors_disc_term(c, lengths * 1.0, lengths * 1.0, nu, alpha,
                                                     lam, gamma, 1.0))(jnp.asarray(costs))
    assert not np.any(np.asarray(grad))


def test_segments_weigh_only_the_trajectories_that_ended():
    costs, lengths, steps = jnp.array([-1.0, -2.0]), jnp.array([10.0, 10.0]), jnp.array([4.0, 6.0])
    both = cvar.authors_disc_term(costs, lengths, steps, -5.0, 0.9, 1.0, 0.9, 1.0)
    first = cvar.authors_disc_term(costs, lengths, steps, -5.0, 0.9, 1.0, 0.9, 1.0,
                                   valid=jnp.array([True, False]))
    assert float(first) == pytest.approx(float(both) * 4 / 10)


def _mean_rewards(cfg, nets, state, disc, ep, expert):
    """Mean GAIL reward −log D_π over the batch's policy pairs and over the expert pairs."""
    p = -gail.step_cost(learner.disc_logits(cfg, nets, state, disc, ep.obs,
                                                   learner.disc_action(cfg, ep)))
    e = -gail.step_cost(learner.disc_logits(cfg, nets, state, disc, expert[0], expert[1]))
    return (float(jnp.sum(jnp.where(ep.mask, p, 0)) / ep.mask.sum()),
            float(jnp.sum(jnp.where(expert[2], e, 0)) / expert[2].sum()))


def test_the_authors_term_raises_every_pairs_reward_where_eq_8_lowers_the_tails(
        reacher, reacher_demos):
    """Every trajectory in ν's tail (ν = −1e6): from one state and batch, a discriminator step
    with the authors' term leaves a higher mean GAIL reward over policy and expert pairs than
    one without it; eq. 8's exact term, which ascends the tail's cost, a lower one on the
    policy's pairs."""
    after = {}
    configs = {mode: dataclasses.replace(EPISODES, nu_init=-1e6, disc_cvar_grad=mode,
                                         disc_lr=1e-4).resolved()  # small: the first-order effect
               for mode in ("none", "authors", "exact")}
    # one batch for all three: the rollout does not depend on the discriminator's term
    state = learner.init_state(configs["none"], reacher, jax.random.PRNGKey(3))
    state, ep = jax.jit(learner.make_phases(configs["none"], reacher, reacher_demos[0]).rollout)(state)
    # the term is the state's setting (HParams), as a sweep's members hold theirs: one program
    # serves the authors' and eq. 8's (none leaves the term out of the program)
    disc = {mode: jax.jit(learner.make_phases(configs[mode], reacher, reacher_demos[0]).discriminator)
            for mode in ("none", "exact")}
    for mode, cfg in configs.items():
        new, _, _, m = disc["none" if mode == "none" else "exact"](state.replace(hp=learner.hparams(cfg)), ep)
        expert = expert_data.flat(expert_data.subsample(reacher_demos[0], cfg.expert_subsample))
        after[mode] = _mean_rewards(cfg, learner.make_nets(cfg, reacher), new, new.disc, ep, expert)
        if mode != "none":
            assert m["train/disc_cvar_term"] != 0.0
    # Adam's first step moves each parameter by the step size along its gradient's sign, so
    # what the authors' term must raise is its own objective, the two sides' mean reward
    assert sum(after["authors"]) > sum(after["none"])
    assert after["exact"][0] < after["none"][0]


def test_nu_init_uniform_draws_from_the_seed_and_leaves_the_rest(reacher):
    cfg = dataclasses.replace(EPISODES, nu_init="uniform")
    zero = learner.init_state(EPISODES, reacher, jax.random.PRNGKey(0))
    draws = [float(learner.init_state(cfg, reacher, jax.random.PRNGKey(s)).nu) for s in (0, 0, 1)]
    assert all(0.0 <= d < 1.0 for d in draws) and draws[0] == draws[1] != draws[2]
    a = learner.init_state(cfg, reacher, jax.random.PRNGKey(0))
    same = jax.tree.map(lambda x, y: bool(jnp.all(x == y)), a.replace(nu=zero.nu), zero)
    assert all(jax.tree.leaves(same))


def test_variant_authors_sets_the_authors_choices_and_a_given_key_wins():
    c = parse_overrides(["variant=authors"])
    assert (c.nu_init, c.nu_scale_by_lambda, c.disc_cvar_grad) == ("uniform", True, "authors")
    c = parse_overrides(["variant=authors", "nu_init=0.25", "disc_cvar_grad=none"])
    assert (c.nu_init, c.nu_scale_by_lambda, c.disc_cvar_grad) == (0.25, True, "none")
    c = parse_overrides(["variant=paper"], base=parse_overrides(["variant=authors"]))
    assert (c.nu_init, c.nu_scale_by_lambda, c.disc_cvar_grad) == (0.0, False, "exact")
    assert Config().variant == "paper" and parse_overrides([]).disc_cvar_grad == "exact"


def test_metrics_say_whether_the_term_acts(reacher, reacher_demos):
    """ν above every R ≤ 0 (nothing in the tail) and far below (everything in it), one step
    each; ν₀ enters only the state, so one compiled step serves both."""
    cfg = dataclasses.replace(EPISODES, nu_init=1.0).resolved()
    step = jax.jit(learner.make_train_step(cfg, reacher, reacher_demos[0]))
    for nu, tail in ((1.0, 0.0), (-1e6, 1.0)):
        state = learner.init_state(dataclasses.replace(cfg, nu_init=nu), reacher, jax.random.PRNGKey(0))
        _, m = step(state)
        m = {k: float(v) for k, v in m.items()}
        # the logged ν is after its step, ∂H_α/∂ν = 1 − (share in the tail)/(1 − α)
        assert m["train/nu"] == pytest.approx(nu - cfg.nu_lr * (1 - tail / (1 - cfg.alpha)), rel=1e-6)
        assert m["train/cvar_tail_frac"] == tail
        assert m["train/cost_max"] <= 0.0 and np.isfinite(m["train/cost_max"])
        if tail == 0.0:  # ν above every R ≤ 0: no weight, and H_α = ν
            assert m["train/cvar_weight_mean"] == 0.0
            assert m["train/disc_cvar_term"] == pytest.approx(-cfg.lambda_cvar * nu)
        else:
            assert m["train/cvar_weight_mean"] > 0.0


def test_one_sweep_trains_gail_and_both_variants_each_as_its_own_run(reacher, reacher_demos):
    """GAIL, RAIL as the paper has it and RAIL as the authors coded it, one vmapped program
    (the variant's choices are traced leaves), each member as a run of its own configured by
    variant=. A large ν step puts every trajectory in ν's tail at the second iteration, so the
    two discriminator terms both act there and the variants part."""
    from rail_jax import members
    from rail_jax.config import VARIANTS

    base = dataclasses.replace(EPISODES, nu_lr=1000.0).resolved()
    ms = [members.Member(0.0, 0.9, 0, None, "paper"), members.Member(0.5, 0.9, 0, None, "paper"),
          members.Member(0.5, 0.9, 0, None, "authors")]
    states = members.init_states(base, reacher, ms)
    step = jax.jit(members.make_step(base, reacher, reacher_demos[0], ms))
    for _ in range(2):
        states, together = step(states)
    for i, m in enumerate(ms):
        alone = dataclasses.replace(base, lambda_cvar=m.lambda_cvar, variant=m.variant,
                                    **VARIANTS[m.variant])
        s = learner.init_state(alone, reacher, jax.random.PRNGKey(0))
        if i == 2:
            assert 0.0 < float(s.nu) < 1.0  # the authors' draw
        one = jax.jit(learner.make_train_step(alone, reacher, reacher_demos[0]))
        for _ in range(2):
            s, metrics = one(s)
        for key in ("train/nu", "train/disc_loss", "train/disc_cvar_term", "train/kl",
                    "train/cvar_tail_frac"):
            np.testing.assert_allclose(together[key][i], metrics[key], rtol=1e-3, atol=1e-4,
                                       err_msg=f"member {i} {key}")
    assert together["train/cvar_tail_frac"][1] == together["train/cvar_tail_frac"][2] == 1.0
    # eq. 8's −λ·H_α(R, ν), large with ν far below every R, against the authors' −λ·w·(the
    # mean reward), w their weight (authors_disc_weights)
    assert together["train/disc_cvar_term"][1] < 10 * together["train/disc_cvar_term"][2] < 0
    assert together["train/disc_cvar_term"][0] == 0.0  # GAIL


def test_a_sweep_over_variants_trains_gail_once_a_seed(tmp_path):
    from rail_jax import members, runs
    from rail_jax.config import ConfigError

    cfg, ms = runs.parse_sweep(["env=hopper", "lambda_cvar=0,0.5", "variant=paper,authors",
                                "seeds=2", f"out={tmp_path / 'new'}"])
    assert [(m.lambda_cvar, m.variant, m.seed) for m in ms] == [
        (0.0, "paper", 0), (0.0, "paper", 1), (0.5, "paper", 0), (0.5, "paper", 1),
        (0.5, "authors", 0), (0.5, "authors", 1)]
    assert members.member_config(cfg, ms[4]).nu_init == "uniform"
    # one variant is the run's own setting, and a key given beside it still wins
    cfg, ms = runs.parse_sweep(["env=hopper", "variant=authors", "nu_init=0.5",
                                f"out={tmp_path / 'new'}"])
    assert (cfg.variant, cfg.nu_init, cfg.disc_cvar_grad) == ("authors", 0.5, "authors")
    assert [m.variant for m in ms] == [None]
    with pytest.raises(ConfigError, match="nu_init: each of several variants sets it"):
        runs.parse_sweep(["variant=paper,authors", "nu_init=0", f"out={tmp_path / 'new'}"])
    with pytest.raises(ConfigError, match="variant: must be one of paper, authors"):
        runs.parse_sweep(["variant=paper,theirs", f"out={tmp_path / 'new'}"])
    # what one program cannot mix: ν₀ from the first batch beside a member's own ν₀
    first_batch = dataclasses.replace(cfg, nu_init=None)
    with pytest.raises(ConfigError, match="nu_init: the members differ"):
        members.check_members(first_batch, [members.Member(0.5, 0.9, 0),
                                            members.Member(0.5, 0.9, 0, None, "authors")])
    episodes = dataclasses.replace(cfg, sampler="episodes", disc_cvar_grad="paper")
    with pytest.raises(ConfigError, match="disc_cvar_grad: the members differ"):
        members.check_members(episodes, [members.Member(0.5, 0.9, 0),
                                         members.Member(0.5, 0.9, 0, None, "authors")])
    members.check_members(episodes, [members.Member(0.5, 0.9, s) for s in range(2)])
