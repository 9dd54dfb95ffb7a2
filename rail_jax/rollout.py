"""Batches of steps, many envs at once: one loop over a vmapped env.step (Algorithm 1, line 3).

`rollout` runs one episode in each env; `rollout_quota` runs episodes back to back in each env
until the batch holds a number of state-action pairs, as openai/imitation samples them (the
`episodes` sampler); `rollout_segment` steps envs whose states persist across iterations a
fixed number of steps, resetting each at its episode's end (the `segments` sampler, brax PPO's
shape)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from rail_jax import envs


def clip_to_box(action: jax.Array) -> jax.Array:
    """The env's action box [-1, 1]: an action already inside it passes unchanged."""
    return jnp.clip(action, -1.0, 1.0)


# How a policy's Gaussian sample reaches the env's box (Config.action_squash).
SQUASH: dict[str, Callable] = {"clip": clip_to_box, "tanh": jnp.tanh}


def as_is(env_state):
    """`place` of a batch on one device: fresh env states stay where XLA puts them."""
    return env_state


class Episodes(NamedTuple):
    """Time-major [T, B, ...] batch of steps: one episode per env (column) cut at T steps, or,
    with `episode` set (`rollout_quota`), whole episodes back to back in each column."""

    obs: jax.Array  # s_t, zeroed where mask is False
    action: jax.Array  # the Gaussian sample a_t, for log-probabilities
    env_action: jax.Array  # squash(a_t), in the action box: what the env gets
    mean: jax.Array  # the behaviour policy's mean at s_t, for the KL
    log_std: jax.Array
    reward: jax.Array  # true env reward
    terminated: jax.Array  # the episode ended at step t by the env (not by the horizon)
    mask: jax.Array  # step t happened: the episode had not ended before t
    final_obs: jax.Array  # [B, Do] s_T, for the value bootstrap at the horizon
    # rollout_quota only (None otherwise):
    episode: jax.Array | None = None  # [T, B] the step's episode, slot·B + column, slot its
    # index within the column: E = T·B ids, of which `valid_episodes` says which ran
    step: jax.Array | None = None  # [T, B] the step's index within its episode
    ends: jax.Array | None = None  # [T, B] its episode ends here, by the env or the time limit
    cut: jax.Array | None = None  # [T, B] which row of cut_obs follows a time-limit end, else -1
    cut_obs: jax.Array | None = None  # [T // length, B, Do] the states after time-limit ends
    # rollout_segment only (None otherwise), with episode, step and ends as above:
    next_obs: jax.Array | None = None  # [T, B, Do] s_{t+1} before any reset: the bootstrap
    # state at the segment's cut and at a time-limit end
    complete: jax.Array | None = None  # [E] the id's episode ended in this batch
    prefix_return: jax.Array | None = None  # [E] its true return before this batch
    prefix_cost: jax.Array | None = None  # [E] its R (eq. 6) before this batch
    prefix_length: jax.Array | None = None  # [E] its steps before this batch

    def episode_sum(self, x):
        """Σ of [T, B] x over each episode's valid steps: [B] one per column, or [T·B] by id."""
        return sum_by_episode(jnp.where(self.mask, x, 0.0), self.episode, self.mask.size)

    def valid_episodes(self):
        """[E] which entries of `episode_sum` are whole episodes (None: all are): with segments,
        those that ended in this batch."""
        if self.complete is not None:
            return self.complete
        return None if self.episode is None else self.episode_sum(jnp.ones(self.mask.shape)) > 0

    def _with_prefix(self, x, prefix):
        return x if prefix is None else x + prefix

    @property
    def returns(self):
        return self._with_prefix(self.episode_sum(self.reward), self.prefix_return)

    @property
    def lengths(self):
        if self.episode is None:
            return jnp.sum(self.mask, axis=0)
        n = self.episode_sum(jnp.ones(self.mask.shape)).astype(jnp.int32)
        return self._with_prefix(n, self.prefix_length)


def sum_by_episode(x, episode, num: int):
    """Σ over the time axis of [T', B] x (a slice of a batch's steps) for each episode: per
    column where `episode` is None, else into `num` sums by the steps' episode ids."""
    if episode is None:
        return jnp.sum(x, axis=0)
    return jax.ops.segment_sum(x.reshape(-1), episode.reshape(-1), num)


def rollout(env, act_fn: Callable, key: jax.Array, num_envs: int, length: int,
            stop_early: bool = False, axis_name: str | None = None,
            squash: Callable = clip_to_box, place: Callable = as_is) -> Episodes:
    """Runs `num_envs` episodes of at most `length` steps.

    act_fn(obs [B, Do], key) -> (action, mean, log_std) samples actions for the whole batch;
    the env gets squash(action). `place` is applied to every batch of fresh resets (a sharding
    constraint that splits the envs over devices, in a run spread over several). Envs keep
    stepping after they terminate (brax has no per-env stop), and those steps are masked out;
    their observations are zeroed so that nothing downstream sees a diverged state.
    stop_early=True stops stepping once every episode has ended (a lax.while_loop writing into
    preallocated buffers; the steps it skips are masked anyway), which early in training, when
    episodes last tens of steps, saves most of the simulation. Both give the same valid steps.
    Under `jax.vmap(..., axis_name=axis_name)` (a sweep's members) the loop runs until every
    member's episodes have ended: the shared stop test keeps the step counter unbatched, where a
    per-member one would make vmap select between old and new copies of every buffer each step.
    """
    reset_key, scan_key = jax.random.split(key)
    state = place(jax.vmap(env.reset)(jax.random.split(reset_key, num_envs)))
    alive = jnp.ones((num_envs,), bool)
    keys = jax.random.split(scan_key, length)

    def step(carry, k):
        state, alive = carry
        obs = jnp.where(alive[:, None], state.obs, 0.0)
        action, mean, log_std = act_fn(obs, k)
        env_action = squash(action)
        state = jax.vmap(env.step)(state, env_action)
        done = state.done > 0
        out = (obs, action, env_action, mean, log_std, jnp.where(alive, state.reward, 0.0),
               alive & done, alive)
        return (state, alive & ~done), out

    if stop_early:
        # The reset state differs from a stepped one in weak types; one step makes the carry's
        # types those the loop body returns.
        (state, alive), first = step((state, alive), keys[0])
        bufs = jax.tree.map(lambda x: jnp.zeros((length,) + x.shape, x.dtype).at[0].set(x), first)

        def body(c):
            t, carry, bufs = c
            carry, out = step(carry, keys[t])
            return t + 1, carry, jax.tree.map(lambda b, x: b.at[t].set(x), bufs, out)

        def running(c):
            any_alive = jnp.any(c[1][1])
            if axis_name is not None:
                any_alive = jax.lax.psum(any_alive.astype(jnp.int32), axis_name) > 0
            return (c[0] < length) & any_alive

        _, (state, alive), out = jax.lax.while_loop(
            running, body, (jnp.int32(1), (state, alive), bufs))
    else:
        (state, alive), out = jax.lax.scan(step, (state, alive), keys)
    final_obs = jnp.where(alive[:, None], state.obs, 0.0)
    return Episodes(*out, final_obs=final_obs)


def quota_horizon(length: int, quota: int) -> int:
    """Buffer steps of `rollout_quota`: a column's last episode starts before `quota` steps and
    lasts at most `length`; rounded up to whole episode lengths, which slices divide."""
    return length * -(-(quota + length - 1) // length)


def rollout_quota(env, act_fn: Callable, key: jax.Array, num_envs: int, length: int, quota: int,
                  axis_name: str | None = None, squash: Callable = clip_to_box,
                  place: Callable = as_is) -> Episodes:
    """Episodes of at most `length` steps back to back in each of `num_envs` envs: an env starts
    another while it has taken fewer than `quota` steps, and every episode started runs to its
    end. So the batch holds at least num_envs·quota state-action pairs of whole episodes, as
    openai/imitation samples trajectories until `min_total_sa` pairs.

    Step t's actions use the key `rollout` gives step t, and the first episodes the same resets,
    so where every episode lasts `length` steps and quota = length this is `rollout`'s batch
    in a longer buffer. Envs reset from keys folded from the step's. The loop stops once every
    env is done (across a sweep's members under `axis_name`, as in `rollout`).
    """
    horizon = quota_horizon(length, quota)
    cols = jnp.arange(num_envs)
    reset_key, scan_key = jax.random.split(key)
    state = place(jax.vmap(env.reset)(jax.random.split(reset_key, num_envs)))
    keys = jax.random.split(scan_key, horizon)
    zeros = jnp.zeros((num_envs,), jnp.int32)
    carry = (state, jnp.ones((num_envs,), bool), zeros, zeros, zeros, zeros,
             jnp.zeros((horizon // length,) + state.obs.shape, state.obs.dtype))

    def any_of(x):
        x = jnp.any(x)
        return x if axis_name is None else jax.lax.psum(x.astype(jnp.int32), axis_name) > 0

    def step(carry, k):
        state, alive, t_ep, slot, taken, n_cut, cut_obs = carry
        obs = jnp.where(alive[:, None], state.obs, 0.0)
        action, mean, log_std = act_fn(obs, k)
        env_action = squash(action)
        state = jax.vmap(env.step)(state, env_action)
        done = alive & (state.done > 0)
        end = done | (alive & (t_ep == length - 1))
        cut = end & ~done
        out = (obs, action, env_action, mean, log_std, jnp.where(alive, state.reward, 0.0), done,
               alive, slot * num_envs + cols, t_ep, end, jnp.where(cut, n_cut, -1))
        row = jnp.minimum(n_cut, cut_obs.shape[0] - 1)
        cut_obs = cut_obs.at[row, cols].set(jnp.where(cut[:, None], state.obs, cut_obs[row, cols]))
        taken = taken + alive
        again = end & (taken < quota)

        def restart(state):
            fresh = place(jax.vmap(env.reset)(jax.random.split(jax.random.fold_in(k, 1), num_envs)))
            pick = lambda f, s: jnp.where(  # noqa: E731
                again.reshape((-1,) + (1,) * (s.ndim - 1)), f, s).astype(s.dtype)
            return jax.tree.map(pick, fresh, state)

        state = jax.lax.cond(any_of(again), restart, lambda s: s, state)
        carry = (state, jnp.where(end, again, alive), jnp.where(end, 0, t_ep + 1), slot + end,
                 taken, n_cut + cut, cut_obs)
        return carry, out

    # As in `rollout`: one step first, so the loop's carry has the types its body returns.
    carry, first = step(carry, keys[0])
    bufs = jax.tree.map(lambda x: jnp.zeros((horizon,) + x.shape, x.dtype).at[0].set(x), first)

    def body(c):
        t, carry, bufs = c
        carry, out = step(carry, keys[t])
        return t + 1, carry, jax.tree.map(lambda b, x: b.at[t].set(x), bufs, out)

    _, carry, out = jax.lax.while_loop(lambda c: (c[0] < horizon) & any_of(c[1][1]), body,
                                       (jnp.int32(1), carry, bufs))
    *steps, episode, t_ep, ends, cut = out
    return Episodes(*steps, final_obs=jnp.zeros_like(carry[0].obs), episode=episode, step=t_ep,
                    ends=ends, cut=jnp.where(steps[-1], cut, -1), cut_obs=carry[-1])


class SegmentCarry(NamedTuple):
    """What `rollout_segment` carries from one iteration to the next, per env [B]."""

    env_state: Any  # the brax State the env's next step starts from (unless `first`)
    first: jax.Array  # its next step starts a new episode, from a fresh reset
    step: jax.Array  # that step's index within its episode
    ret: jax.Array  # true return of its running episode so far
    cost: jax.Array  # R (eq. 6) of its running episode so far; the learner adds each batch's


def init_segments(env, num_envs: int) -> SegmentCarry:
    """Every env about to start an episode. The state is a placeholder of the right shapes and
    types (zeros, no simulation): `first` makes the first step take a fresh reset instead."""
    zeros = jnp.zeros((num_envs,), jnp.float32)
    return SegmentCarry(jax.tree.map(lambda s: jnp.zeros((num_envs, *s.shape), s.dtype),
                                     envs.reset_shapes(env)),
                        jnp.ones((num_envs,), bool), jnp.zeros((num_envs,), jnp.int32), zeros, zeros)


def rollout_segment(env, act_fn: Callable, key: jax.Array, carry: SegmentCarry, steps: int,
                    length: int, squash: Callable = clip_to_box,
                    place: Callable = as_is) -> tuple[Episodes, SegmentCarry]:
    """`steps` steps of every env, from where the last segment left it; an env whose episode
    ends (terminated by the env, or at `length` steps) starts another at its next step.

    Resets are lazy and drawn once a segment: an env starting an episode takes the state of its
    column in one batch of resets from this segment's key, so an env that starts two episodes
    within a segment starts both from the same state (the policy's noise still parts them), and
    the simulation pays one reset a segment instead of one a step. The keys are split as
    `rollout` splits them, so where every env starts an episode at the segment's start and it
    lasts `steps` = `length` steps, the batch is `rollout`'s.

    Episode ids are as in `rollout_quota` (slot·B + column, slot 0 the episode running at the
    segment's start); `complete` marks those that end in the segment and the prefix fields hold
    what their steps before it added. Every step of the batch is valid (mask all True).
    """
    num_envs = carry.first.shape[0]
    cols = jnp.arange(num_envs)
    reset_key, scan_key = jax.random.split(key)
    fresh = place(jax.vmap(env.reset)(jax.random.split(reset_key, num_envs)))
    keys = jax.random.split(scan_key, steps)

    def pick(take, new, old):
        return jax.tree.map(lambda n, o: jnp.where(take.reshape((-1,) + (1,) * (o.ndim - 1)),
                                                   n, o).astype(o.dtype), new, old)

    def step(c, k):
        state, first, t_ep, slot = c
        state = pick(first, fresh, state)
        t_ep = jnp.where(first, 0, t_ep)
        obs = state.obs
        action, mean, log_std = act_fn(obs, k)
        env_action = squash(action)
        # the carry keeps its own (strong) types: brax's step returns some weak-typed leaves
        nxt = jax.tree.map(lambda n, o: n.astype(o.dtype), jax.vmap(env.step)(state, env_action),
                           state)
        done = nxt.done > 0
        end = done | (t_ep == length - 1)
        out = (obs, action, env_action, mean, log_std, nxt.reward, done, slot * num_envs + cols,
               t_ep, end, nxt.obs)
        return (nxt, end, t_ep + 1, slot + end), out

    (state, first, t_next, _), out = jax.lax.scan(
        step, (carry.env_state, carry.first, carry.step, jnp.zeros((num_envs,), jnp.int32)), keys)
    obs, action, env_action, mean, log_std, reward, done, episode, t_ep, ends, next_obs = out
    n_ids = steps * num_envs

    def slot0(x):
        return jnp.zeros((n_ids,), x.dtype).at[:num_envs].set(jnp.where(carry.first, 0, x))

    ep = Episodes(obs, action, env_action, mean, log_std, reward, done,
                  jnp.ones(done.shape, bool), final_obs=state.obs, episode=episode, step=t_ep,
                  ends=ends, next_obs=next_obs,
                  complete=sum_by_episode(ends.astype(jnp.int32), episode, n_ids) > 0,
                  prefix_return=slot0(carry.ret), prefix_cost=slot0(carry.cost),
                  prefix_length=slot0(carry.step))
    carry = SegmentCarry(state, first, t_next, running_episode(ep, ep.returns), carry.cost)
    return ep, carry


def running_episode(ep: Episodes, per_episode):
    """[B] each column's entry of the [E] `per_episode` for the episode still running at the
    segment's end (0 where the column's last step ended one)."""
    return jnp.where(ep.ends[-1], 0.0, per_episode[ep.episode[-1]])
