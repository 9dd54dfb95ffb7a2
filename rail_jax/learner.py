"""One RAIL iteration (paper Algorithm 1) as a pure function `train_step(state) -> (state, metrics)`.

rollout → discriminator (Adam, with its CVaR term) → costs and R (eq. 6) with the updated D →
GAE and value regression → TRPO on the standardized advantage minus the CVaR weights (eq. A.2)
→ ν step (eq. A.3) → normalizer update. λ_CVaR = 0 gives GAIL's update exactly.

With sampler=segments a trajectory's steps can fall in several iterations' batches. Each step
is costed once, by the discriminator of the iteration that sampled it (after that iteration's
update), and the env carries its running R. The CVaR term then works on the trajectories that
end in the batch: their R (the earlier steps' costs as constants, this batch's through D) gives
ν's step, H_α and the discriminator's term, and their steps in this batch carry the policy
weight (R − ν)⁺; their earlier steps served earlier policy steps and are not revisited, and the
steps of trajectories still running at the cut carry none.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax
from brax.training.acme import running_statistics
from jax.flatten_util import ravel_pytree

from rail_jax import advantages, chunks, cvar, envs, expert_data, gail, metrics, networks, trpo
from rail_jax.config import Config
from rail_jax.rollout import (
    SQUASH,
    Episodes,
    as_is,
    init_segments,
    quota_horizon,
    rollout,
    rollout_quota,
    rollout_segment,
    running_episode,
    sum_by_episode,
)
from rail_jax.state import HParams, TrainState


class Demos(NamedTuple):
    """Expert demonstrations, right-padded: obs [N, T, Do], act [N, T, Da], length [N]."""

    obs: jax.Array
    act: jax.Array
    length: jax.Array


class Nets(NamedTuple):
    policy: networks.Network
    value: networks.Network
    disc: networks.Network


def make_nets(cfg: Config, env) -> Nets:
    hidden = (cfg.hidden, cfg.hidden)
    o, a = envs.observation_size(env), env.action_size
    return Nets(networks.make_policy(o, a, hidden, cfg.policy_std, cfg.policy_log_std_init),
                networks.make_value(o, hidden),
                networks.make_discriminator(o, a, hidden, cfg.disc_input_norm))


def disc_logits(cfg: Config, nets: Nets, state: TrainState, params, obs, act):
    """D's logits of pairs, standardized as cfg.disc_input_norm says."""
    return nets.disc.apply(state.disc_norm if cfg.disc_input_norm else state.norm, params, obs, act)


def disc_action(cfg: Config, ep: Episodes) -> jax.Array:
    """The policy's actions as D sees them: in the space the demonstrations' actions are
    mapped to (expert_data.unsquash), the Gaussian sample itself under tanh."""
    return ep.action if cfg.action_squash == "tanh" else ep.env_action


def _optimizers(cfg: Config, disc_lr):
    """The value net's and D's Adam; D's step size may be traced (a sweep's leaf): Adam's state
    does not depend on it."""
    return optax.adam(cfg.value_lr), optax.adam(disc_lr)


def hparams(cfg: Config) -> HParams:
    """A run's traced settings (HParams) from its resolved config."""
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return HParams(lambda_cvar=f32(cfg.lambda_cvar), alpha=f32(cfg.alpha), disc_lr=f32(cfg.disc_lr),
                   nu_scale_by_lambda=f32(cfg.nu_scale_by_lambda),
                   disc_authors=f32(cfg.disc_cvar_grad == "authors"))


def nu_start(cfg: Config) -> tuple[jax.Array, jax.Array]:
    """ν₀ as (drawn, value): drawn = 1 for nu_init=uniform, the authors' `np.random.random()`,
    drawn in `init_state` from a key folded off the run's (the other keys' stream is left as it
    is, so a RAIL run and its GAIL twin of one seed share every other draw); else ν₀ = value
    (0 for nu_init=none, until the first batch sets its VaR). Two traced leaves, so members of
    one sweep may start ν differently."""
    drawn = cfg.nu_init == "uniform"
    value = 0.0 if drawn or cfg.nu_init is None else cfg.nu_init
    return jnp.asarray(float(drawn), jnp.float32), jnp.asarray(value, jnp.float32)


def init_state(cfg: Config, env, key: jax.Array, hp: HParams | None = None,
               nu0: tuple[jax.Array, jax.Array] | None = None) -> TrainState:
    """A fresh state; `hp` and `nu0` (`nu_start`) default to the config's and may be traced
    (a sweep's members)."""
    cfg = cfg.resolved()
    return _init_state(cfg, env, key, hparams(cfg) if hp is None else hp,
                       nu_start(cfg) if nu0 is None else nu0)


# One program rather than hundreds of eagerly dispatched initializers, each compiled apart:
# a run starts seconds sooner, and the program is kept in a persistent compilation cache.
@functools.partial(jax.jit, static_argnums=(0, 1))
def _init_state(cfg: Config, env, key: jax.Array, hp: HParams, nu0) -> TrainState:
    nets = make_nets(cfg, env)
    value_tx, disc_tx = _optimizers(cfg, cfg.disc_lr)
    key, kp, kv, kd = jax.random.split(key, 4)
    value, disc = nets.value.init(kv), nets.disc.init(kd)
    o = envs.observation_size(env)
    drawn, nu_value = nu0
    state = TrainState(
        policy=nets.policy.init(kp), value=value, disc=disc,
        value_opt=value_tx.init(value), disc_opt=disc_tx.init(disc),
        nu=jnp.where(drawn > 0, jax.random.uniform(jax.random.fold_in(key, 0x6e75), (), jnp.float32),
                     nu_value),
        hp=hp,
        norm=running_statistics.init_state(jnp.zeros((o,), jnp.float32)),
        disc_norm=running_statistics.init_state(jnp.zeros((o + env.action_size,), jnp.float32)),
        sampler=init_segments(env, cfg.num_envs) if cfg.sampler == "segments" else None,
        key=key, iteration=jnp.zeros((), jnp.int32), env_steps=jnp.zeros((), jnp.float32),
    )
    # Python scalars (brax's normalizer holds one) and weak types would make the state that
    # train_step returns a different jit signature from this one: a second compilation.
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.asarray(x).dtype), state)


def make_act_fn(nets: Nets, state: TrainState, deterministic: bool = False):
    def act(obs, key):
        mean, log_std = nets.policy.apply(state.norm, state.policy, obs)
        noise = 0.0 if deterministic else jax.random.normal(key, mean.shape)
        return mean + jnp.exp(log_std) * noise, mean, log_std

    return act


def _update_disc(cfg, nets, state, ep: Episodes, expert, with_cvar: bool, n_chunks: int,
                 live=None):
    """Adam steps on −(eq. 3's objective + entropy bonus + λ·H_α(R(D), ν)) (Algorithm 1, line 5).
    The policy batch's terms are summed over `n_chunks` slices of time steps, the first `live`
    of them (see chunks.live)."""
    _, disc_tx = _optimizers(cfg, state.hp.disc_lr)
    e_obs, e_act, e_mask = expert
    discount = (cfg.gamma ** jnp.arange(ep.mask.shape[0], dtype=jnp.float32)[:, None]
                if ep.step is None else cfg.gamma ** ep.step.astype(jnp.float32))
    discount = jnp.broadcast_to(discount, ep.mask.shape)

    def loss_fn(params):
        def slice_sums(d):
            obs, act, mask, disc_t, episode = d
            logits = disc_logits(cfg, nets, state, params, obs, act)
            c = jnp.where(mask, gail.step_cost(logits), 0.0)
            return (gail.side_sums(logits, mask, True),
                    sum_by_episode(c * disc_t, episode, ep.mask.size),
                    sum_by_episode(c, episode, ep.mask.size))

        policy, costs, cost_sums = chunks.chunked_sum(
            slice_sums, (ep.obs, disc_action(cfg, ep), ep.mask, discount, ep.episode), n_chunks,
            live)
        e_logits = disc_logits(cfg, nets, state, params, e_obs, e_act)
        loss, acc = gail.loss_from_sums(policy, gail.side_sums(e_logits, e_mask, False),
                                        cfg.disc_ent_coef)
        term = jnp.zeros((), jnp.float32)
        if with_cvar and cfg.disc_cvar_grad != "none":
            if ep.prefix_cost is not None:  # the earlier steps' costs, constants here
                costs = costs + ep.prefix_cost
            lengths, valid = ep.lengths.astype(jnp.float32), ep.valid_episodes()
            if cfg.disc_cvar_grad == "paper":
                h = cvar.disc_objective_from_sums(costs, cost_sums, lengths, state.nu,
                                                  state.hp.alpha, cfg.gamma, "paper", valid)
            else:  # eq. 8's or the authors' term, as the member's hp.disc_authors says
                # R by the discriminator this step starts from, as their code costs the batch
                # before it fits D; the mean reward gives both sides equal weight, as their
                # equal-sized expert sample does
                e_cost = jnp.where(e_mask, gail.step_cost(e_logits), 0.0)
                mean_reward = -0.5 * (jnp.sum(cost_sums) / jnp.maximum(ep.mask.sum(), 1)
                                      + jnp.sum(e_cost) / jnp.maximum(e_mask.sum(), 1))
                authors = cvar.authors_disc_term(jax.lax.stop_gradient(costs), lengths,
                                                 ep.episode_sum(jnp.ones(ep.mask.shape)),
                                                 state.nu, state.hp.alpha, state.hp.lambda_cvar,
                                                 cfg.gamma, mean_reward, valid)
                exact = cvar.h_alpha(costs, state.nu, state.hp.alpha, valid)
                h = jnp.where(state.hp.disc_authors > 0, authors, exact)
            # eq. 8: D ascends λ·H_α; the authors' loss is loss_AL − λ·term, the same form
            term = -state.hp.lambda_cvar * h
            loss = loss + term
        return loss, (acc, term)

    def step(carry, _):
        params, opt = carry
        (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt = disc_tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), opt), (loss, aux)

    (params, opt), (loss, (acc, term)) = jax.lax.scan(step, (state.disc, state.disc_opt), None,
                                                      length=cfg.disc_steps)
    return params, opt, loss[-1], acc[0], term[0]


def _update_value(cfg, nets, state, ep: Episodes, time_frac, targets, n_chunks: int, live=None):
    value_tx, _ = _optimizers(cfg, state.hp.disc_lr)
    n = jnp.maximum(ep.mask.sum(), 1)

    def loss_fn(params):
        def squared_error(d):
            obs, frac, target, mask = d
            v = nets.value.apply(state.norm, params, obs, frac)
            return jnp.sum(jnp.where(mask, (v - target) ** 2, 0.0))

        return chunks.chunked_sum(squared_error, (ep.obs, time_frac, targets, ep.mask), n_chunks,
                                  live) / n

    def step(carry, _):
        params, opt = carry
        loss, grads = jax.value_and_grad(loss_fn)(params)
        updates, opt = value_tx.update(grads, opt, params)
        return (optax.apply_updates(params, updates), opt), loss

    (params, opt), loss = jax.lax.scan(step, (state.value, state.value_opt), None,
                                       length=cfg.value_steps)
    return params, opt, (loss[-1] if cfg.value_steps else jnp.float32(0.0))


def policy_objectives(cfg, nets, state, ep: Episodes, adv, n_chunks: int, live=None):
    """(surrogate, kl, entropy) of flat policy parameters θ over the valid steps of `ep`: TRPO's
    E[π_θ/π_old · adv] (+ entropy bonus), mean KL(π_old || π_θ), and π_θ's mean entropy, each
    summed over `n_chunks` slices of time steps (the first `live` of them); and the θ of
    `state`'s policy with its unravel."""
    theta0, unravel = ravel_pytree(state.policy)
    n = jnp.maximum(ep.mask.sum(), 1)
    old_logp = networks.gaussian_log_prob(ep.mean, ep.log_std, ep.action)
    data = (ep.obs, ep.action, ep.mean, ep.log_std, old_logp, adv, ep.mask)

    def masked_mean(term):
        def mean_of(theta):
            def slice_sum(d):
                mean, log_std = nets.policy.apply(state.norm, unravel(theta), d[0])
                return jnp.sum(jnp.where(d[-1], term(mean, log_std, d), 0.0))

            return chunks.chunked_sum(slice_sum, data, n_chunks, live) / n

        return mean_of

    def surrogate_term(mean, log_std, d):
        _, action, _, _, logp_old, a, _ = d
        ratio = jnp.exp(networks.gaussian_log_prob(mean, log_std, action) - logp_old)
        return ratio * a + cfg.policy_ent_coef * networks.gaussian_entropy(log_std)

    return (masked_mean(surrogate_term),
            masked_mean(lambda mean, log_std, d: networks.gaussian_kl(d[2], d[3], mean, log_std)),
            masked_mean(lambda mean, log_std, d: networks.gaussian_entropy(log_std)),
            theta0, unravel)


def _update_policy(cfg, nets, state, ep: Episodes, adv, n_chunks: int, live=None):
    """TRPO on the surrogate (Algorithm 1, line 6)."""
    surrogate, kl, entropy, theta0, unravel = policy_objectives(cfg, nets, state, ep, adv,
                                                                n_chunks, live)
    theta, info = trpo.trpo_step(surrogate, kl, theta0, cfg.max_kl, cfg.cg_damping,
                                 cfg.cg_iters, cfg.line_search_steps, cfg.kl_wall,
                                 cfg.accept_ratio)
    return unravel(theta), info, entropy(theta)


def _first_nu(cfg, nets, state, ep: Episodes):
    """ν₀ = VaR_α of the first batch's trajectory costs R, the minimizer of H_α on that sample
    (nu_init=None). Not the default: with lr 0.01, ν then trails a quantile that moves far faster
    than it can, and RAIL stops learning (README, Status)."""
    logits = disc_logits(cfg, nets, state, state.disc, ep.obs, disc_action(cfg, ep))
    valid = ep.valid_episodes()
    var = metrics.var_cvar(trajectory_costs(cfg, ep, gail.step_cost(logits)), state.hp.alpha,
                           valid)[0]
    # a first segment in which no episode ended leaves ν at 0
    return var if valid is None else jnp.where(jnp.any(valid), var, 0.0)


def trajectory_costs(cfg, ep: Episodes, step_cost):
    """R (paper eq. 6) of each episode of `ep` (see `Episodes.episode_sum`), with what its steps
    before this batch added (sampler=segments)."""
    r = cvar.discounted_cost(step_cost, ep.mask, cfg.gamma, ep.step, ep.episode)
    return r if ep.prefix_cost is None else r + ep.prefix_cost


def _by_step(ep: Episodes, x):
    """[T, B] each step's entry of the per-episode x."""
    return x[None, :] if ep.episode is None else x[ep.episode]


def _std(x, valid):
    if valid is None:
        return jnp.std(x)
    return jnp.sqrt(cvar.sample_mean((x - cvar.sample_mean(x, valid)) ** 2, valid))


class Phases(NamedTuple):
    """One iteration split where its work changes nature, so the benchmark can time each part;
    `make_train_step` composes them. Each takes and returns the state, updating its own fields."""

    rollout: Callable  # state -> (state, ep)
    discriminator: Callable  # (state, ep) -> (state, step_cost, rewards, metrics)
    value: Callable  # (state, ep, rewards) -> (state, adv, metrics)
    policy: Callable  # (state, ep, step_cost, adv) -> (state, metrics)
    finish: Callable  # (state, ep, step_cost) -> (state, metrics)


def make_phases(cfg: Config, env, demos: Demos | None = None, with_cvar: bool = True,
                axis_name: str | None = None, env_sharding=None) -> Phases:
    """The four parts of one iteration (rollout, discriminator, value, policy with ν) and the
    bookkeeping after them; see `make_train_step`."""
    cfg = cfg.resolved()
    nets = make_nets(cfg, env)
    length = envs.task(cfg.env).episode_length
    segments = cfg.sampler == "segments"
    quota = 0 if segments else -(-cfg.min_total_sa // cfg.num_envs)  # 0: one episode an env
    horizon = cfg.segment_steps if segments else quota_horizon(length, quota) if quota else length
    n_chunks = chunks.count(horizon, cfg.num_envs, cfg.chunk_samples, cfg.time_slices)

    def live(ep: Episodes):
        return chunks.live(ep.mask, n_chunks, axis_name)
    squash = SQUASH[cfg.action_squash]
    place = as_is if env_sharding is None else (
        lambda st: jax.lax.with_sharding_constraint(st, env_sharding))
    imitate = cfg.reward == "gail"
    if imitate and demos is None:
        raise ValueError("reward='gail' needs expert demonstrations")
    expert = (expert_data.flat(expert_data.unsquash(
        expert_data.subsample(demos, cfg.expert_subsample), cfg.action_squash))
        if imitate else None)
    with_cvar = with_cvar and imitate
    # reward=env (training an expert) has no demonstrations: its statistics are the policy's own
    expert_norm = cfg.obs_norm == "expert" and imitate
    if expert_norm:
        obs_stats = expert_data.statistics(expert[0], expert[2])
    if imitate and cfg.disc_input_norm:
        pair_stats = expert_data.statistics(jnp.concatenate(expert[:2], -1), expert[2])

    def do_rollout(state: TrainState):
        if expert_norm:
            state = state.replace(norm=obs_stats)
        key, k_roll = jax.random.split(state.key)
        act = make_act_fn(nets, state)
        if segments:
            ep, carry = rollout_segment(env, act, k_roll, state.sampler, cfg.segment_steps, length,
                                        squash, place)
            state = state.replace(sampler=carry)
        elif quota:
            ep = rollout_quota(env, act, k_roll, cfg.num_envs, length, quota, axis_name, squash,
                               place)
        else:
            ep = rollout(env, act, k_roll, cfg.num_envs, length, cfg.rollout_stop_early, axis_name,
                         squash, place)
        state = state.replace(key=key)
        if with_cvar and cfg.nu_init is None:
            state = state.replace(nu=jax.lax.cond(
                state.iteration == 0, lambda: _first_nu(cfg, nets, state, ep), lambda: state.nu))
        return state, ep

    def do_discriminator(state: TrainState, ep: Episodes):
        if not imitate:
            return state, -ep.reward, ep.reward, {}
        m = {}
        if cfg.disc_input_norm:
            # openai/imitation: started from the expert's pairs, then updated by each batch's
            # policy and expert pairs before D's steps
            norm = jax.tree.map(lambda a, b: jnp.where(state.iteration == 0, a, b), pair_stats,
                                state.disc_norm)
            norm = running_statistics.update(
                norm, jnp.concatenate([ep.obs, disc_action(cfg, ep)], -1),
                weights=ep.mask.astype(jnp.float32))
            norm = running_statistics.update(norm, jnp.concatenate(expert[:2], -1),
                                             weights=expert[2].astype(jnp.float32))
            state = state.replace(disc_norm=norm)
        disc, disc_opt, m["train/disc_loss"], m["train/disc_accuracy"], term = _update_disc(
            cfg, nets, state, ep, expert, with_cvar, n_chunks, live(ep))
        if with_cvar:  # the CVaR term's share of D's loss at its first step this iteration
            m["train/disc_cvar_term"] = term
        logits = disc_logits(cfg, nets, state, disc, ep.obs, disc_action(cfg, ep))
        step_cost = jnp.where(ep.mask, gail.step_cost(logits), 0.0)
        return state.replace(disc=disc, disc_opt=disc_opt), step_cost, -step_cost, m

    def do_value(state: TrainState, ep: Episodes, rewards):
        value_of = lambda obs, frac: nets.value.apply(state.norm, state.value, obs, frac)  # noqa: E731
        if ep.episode is None:
            t = jnp.arange(length, dtype=jnp.float32)
            time_frac = jnp.broadcast_to((t / length)[:, None], ep.mask.shape)
            values = value_of(ep.obs, time_frac)
            bootstrap = value_of(ep.final_obs, jnp.ones((cfg.num_envs,), jnp.float32))
            adv, targets = advantages.gae(rewards, values, bootstrap, ep.terminated, ep.mask,
                                          cfg.gamma, cfg.gae_lambda)
        elif ep.next_obs is not None:
            time_frac = ep.step.astype(jnp.float32) / length
            values = value_of(ep.obs, time_frac)
            next_values = value_of(ep.next_obs, (ep.step + 1).astype(jnp.float32) / length)
            adv, targets = advantages.gae_segments(rewards, values, next_values, ep.terminated,
                                                   ep.ends, cfg.gamma, cfg.gae_lambda)
        else:
            time_frac = ep.step.astype(jnp.float32) / length
            values = value_of(ep.obs, time_frac)
            # a time-limit end bootstraps from the state after it, a termination from nothing
            cut_values = value_of(ep.cut_obs, jnp.ones(ep.cut_obs.shape[:2], jnp.float32))
            after_cut = cut_values[jnp.maximum(ep.cut, 0), jnp.arange(cfg.num_envs)[None, :]]
            later = jnp.concatenate([values[1:], jnp.zeros_like(values[:1])], axis=0)
            next_values = jnp.where(ep.ends, jnp.where(ep.cut >= 0, after_cut, 0.0), later)
            adv, targets = advantages.gae_from_next(rewards, values, next_values, ep.ends,
                                                    ep.mask, cfg.gamma, cfg.gae_lambda)
        value, value_opt, loss = _update_value(cfg, nets, state, ep, time_frac, targets,
                                               n_chunks, live(ep))
        state = state.replace(value=value, value_opt=value_opt)
        return state, advantages.standardize(adv, ep.mask), {"train/value_loss": loss}

    def do_policy(state: TrainState, ep: Episodes, step_cost, adv):
        m, nu = {}, state.nu
        if with_cvar:
            valid = ep.valid_episodes()
            traj_cost = trajectory_costs(cfg, ep, step_cost)
            w = cvar.policy_weights(traj_cost, state.nu, state.hp.alpha, state.hp.lambda_cvar)
            if valid is not None:  # no weight for a trajectory still running at the cut
                w = jnp.where(valid, w, 0.0)
            adv = jnp.where(ep.mask, adv - _by_step(ep, w), 0.0)
            nu = cvar.nu_step(state.nu, traj_cost, state.hp.alpha, state.hp.lambda_cvar,
                              cfg.nu_lr, state.hp.nu_scale_by_lambda, valid)
            m["train/cvar_weight_mean"] = cvar.sample_mean(w, valid)
            m["train/h_alpha"] = cvar.h_alpha(traj_cost, state.nu, state.hp.alpha, valid)
            # whether and when the term acts: the share of trajectories in ν's tail, and the
            # largest R (where it stands against ν); NaN where no trajectory ended
            tail = (traj_cost >= state.nu).astype(jnp.float32)
            some = jnp.any(valid) if valid is not None else True
            m["train/cvar_tail_frac"] = jnp.where(some, cvar.sample_mean(tail, valid), jnp.nan)
            m["train/cost_max"] = jnp.where(some, jnp.max(
                traj_cost if valid is None else jnp.where(valid, traj_cost, -jnp.inf)), jnp.nan)
        policy, info, entropy = _update_policy(cfg, nets, state, ep, adv, n_chunks, live(ep))
        m.update({"train/kl": info.kl, "train/step_accepted": info.accepted.astype(jnp.float32),
                  "train/surrogate_gain": info.improvement, "train/entropy": entropy})
        return state.replace(policy=policy, nu=nu), m

    def do_finish(state: TrainState, ep: Episodes, step_cost):
        if not expert_norm:
            state = state.replace(norm=running_statistics.update(
                state.norm, ep.obs, weights=ep.mask.astype(jnp.float32)))
        valid = ep.valid_episodes()
        returns, traj_cost = ep.returns, trajectory_costs(cfg, ep, step_cost)
        if segments:  # the running episodes' R, with this batch's steps costed by the new D
            state = state.replace(sampler=state.sampler._replace(
                cost=running_episode(ep, traj_cost)))
        var, cvar_true = metrics.var_cvar(-returns, state.hp.alpha, valid)
        steps = state.env_steps + ep.mask.sum().astype(jnp.float32)
        n = ep.mask.shape[1] if valid is None else jnp.sum(valid)
        # a segment in which no episode ended has no episode statistics
        of_episodes = lambda x: jnp.where(n > 0, x, jnp.nan)  # noqa: E731
        m = {
            "train/return_mean": of_episodes(cvar.sample_mean(returns, valid)),
            "train/return_std": of_episodes(_std(returns, valid)),
            "train/episode_length": of_episodes(cvar.sample_mean(ep.lengths.astype(jnp.float32),
                                                                 valid)),
            "train/gail_cost_mean": of_episodes(cvar.sample_mean(traj_cost, valid)),
            "train/true_cost_var": of_episodes(var),
            "train/true_cost_cvar": of_episodes(cvar_true),
            "train/episodes": jnp.asarray(n, jnp.float32),
            "train/nu": state.nu,
            "train/env_steps": steps,
        }
        return state.replace(iteration=state.iteration + 1, env_steps=steps), m

    return Phases(do_rollout, do_discriminator, do_value, do_policy, do_finish)


def make_train_step(cfg: Config, env, demos: Demos | None = None, with_cvar: bool = True,
                    axis_name: str | None = None, env_sharding=None):
    """Builds the pure `train_step(state) -> (state, metrics)` of one iteration.

    with_cvar=False leaves the CVaR terms out of the program altogether (plain GAIL); it exists
    so tests can check that λ_CVaR = 0 reproduces it. reward="env" trains on the true reward
    (no discriminator, no CVaR): that is how experts are trained. A sweep passes the `axis_name`
    it vmaps over, so that the members' rollouts stop together (see `rollout.rollout`). A run
    spread over devices passes the `env_sharding` its env states are split by
    (`members.spread_envs`), so that fresh resets are split the same way.
    """
    p = make_phases(cfg, env, demos, with_cvar, axis_name, env_sharding)

    def train_step(state: TrainState):
        state, ep = p.rollout(state)
        state, step_cost, rewards, m_disc = p.discriminator(state, ep)
        state, adv, m_value = p.value(state, ep, rewards)
        state, m_policy = p.policy(state, ep, step_cost, adv)
        state, m_finish = p.finish(state, ep, step_cost)
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in
                                    jax.tree.leaves((state.policy, state.value, state.disc))]))
        return state, {**m_disc, **m_value, **m_policy, **m_finish,
                       "train/params_finite": finite.astype(jnp.float32)}

    return train_step
