"""Every setting of a run, typed, with defaults; `key=value` overrides from the command line.

Settings left at None take the task's preset from the paper's Table 1 (see rail_jax.envs).
"""

from __future__ import annotations

import dataclasses

from rail_jax import envs, options
from rail_jax.options import ConfigError, above, at_least, check, option, parse, within

__all__ = ["Config", "ConfigError", "from_dict", "parse_overrides", "record", "to_dict", "validate"]

POSITIVE, NON_NEGATIVE = at_least(1), at_least(0)

# What `variant=` sets: the paper's RAIL (the defaults), or the authors' code's (github
# Santara/RAIL adb9eed: policyopt/CVaR.py and policyopt/imitation.py).
VARIANTS = {
    "paper": {"nu_init": 0.0, "nu_scale_by_lambda": False, "disc_cvar_grad": "exact"},
    "authors": {"nu_init": "uniform", "nu_scale_by_lambda": True, "disc_cvar_grad": "authors"},
}


@dataclasses.dataclass(frozen=True)
class Config:
    env: str = option("reacher", "the task", choices=tuple(envs.TASKS))
    lambda_cvar: float | None = option(
        None, "λ_CVaR, the weight of the CVaR term (paper eq. 8); 0 is GAIL; none: Table 1's "
        "(reacher 0.25, hopper 0.5, ...)", check=at_least(0))
    alpha: float = option(0.9, "α of CVaR_α", check=within(0, 1))
    nu_lr: float = option(0.01, "ν's step size (gradient descent on H_α)", check=at_least(0))
    variant: str = option(
        "paper", "paper: RAIL as the paper's equations; authors: as the authors' code has it "
        "(nu_init=uniform nu_scale_by_lambda=true disc_cvar_grad=authors, each key given "
        "beside it still winning)", choices=tuple(VARIANTS))
    nu_init: float | str | None = option(
        0.0, "ν's start: a number; uniform: drawn uniform in [0, 1) from the seed, as the "
        "authors' code does; none: VaR_α of the first batch's costs R (docs/choices.md)",
        check=(lambda v: not isinstance(v, str) or v == "uniform", "a number, none or uniform"))
    nu_scale_by_lambda: bool = option(False, "the authors' code's ν step, scaled by λ_CVaR")
    seed: int = option(0, "seed of the initial parameters and of every sampling key", check=NON_NEGATIVE)
    sampler: str = option(
        "segments", "segments: envs persist across iterations and step segment_steps each "
        "(brax PPO's shape); episodes: whole episodes, the paper's algorithm",
        choices=("segments", "episodes"))
    num_envs: int | None = option(None, "parallel envs; none: the task's (rail_jax.envs.TASKS)",
                                  check=POSITIVE)
    segment_steps: int | None = option(
        None, "segments: steps of every env an iteration; none: the task's, num_envs × "
        "segment_steps >= 50,000 pairs as openai/imitation's min_total_sa", check=POSITIVE)
    iterations: int | None = option(None, "training iterations; none: Table 1's (reacher 200, "
                                    "humanoid 1500, ...)", check=POSITIVE)
    expert: str | None = option(None, "demonstrations (.npz); none: the env's shipped ones")
    expert_trajectories: int | None = option(
        None, "demonstrations used; none: Table 1's (reacher 18, humanoid 240, ...)", check=POSITIVE)
    expert_subsample: int = option(
        20, "every k-th pair of each demonstration from a random offset (openai/imitation's "
        "data_subsamp_freq, 20 there); 1: every pair", check=POSITIVE)
    obs_norm: str = option(
        "expert", "expert: the policy's and value's observation statistics are the "
        "demonstrations' and stay fixed (openai/imitation's obsnorm_mode=expertdata); online: "
        "running statistics of the policy's own observations", choices=("expert", "online"))
    disc_input_norm: bool = option(
        True, "the discriminator standardizes observations and actions by its own running "
        "statistics of expert and policy pairs, started from the expert's (openai/imitation's); "
        "false: the policy's observation statistics, raw actions")
    out: str | None = option(None, "the run directory; none: runs/<env>-<time>")
    resume: str | None = option(None, "a run directory to continue from its last checkpoint")
    overwrite: bool = option(False, "out= a directory that holds a run: replace it whole "
                             "(else refused)")
    reward: str = option("gail", "gail: imitate; env: TRPO on the true reward",
                         choices=("gail", "env"))
    gamma: float = option(0.995, "discount γ", check=within(0, 1, (False, True)))
    gae_lambda: float = option(0.97, "GAE's λ", check=within(0, 1, (True, True)))
    max_kl: float = option(0.01, "TRPO's trust region: the largest mean KL of a policy step",
                           check=above(0))
    cg_damping: float = option(0.1, "damping added to the Fisher-vector product",
                               check=at_least(0))
    cg_iters: int = option(10, "conjugate-gradient iterations of a TRPO step", check=POSITIVE)
    line_search_steps: int = option(10, "backtracking steps of TRPO's line search", check=POSITIVE)
    kl_wall: float = option(
        2.0, "the line search rejects a step of mean KL above kl_wall × max_kl (openai/imitation's "
        "'hard KL wall', 2; 1: TRPO's constraint as the paper states it)", check=at_least(1))
    accept_ratio: float = option(
        0.1, "the line search wants at least this share of the gain the surrogate's gradient "
        "predicts for a step (openai/imitation's accept_ratio, 0.1; 0: any gain)",
        check=within(0, 1, (True, False)))
    policy_std: str = option(
        "param", "param: a state-independent log-std vector, as the authors' code "
        "(openai/imitation's GaussianPolicy) has; network: the 2·Da outputs the paper's §4 "
        "describes", choices=("network", "param"))
    policy_log_std_init: float = option(
        0.0, "the policy's initial log-std (openai/imitation's init_logstdev, 0 there); "
        "policy_std=network: an offset of its log-std output")
    action_squash: str = option(
        "clip", "how the Gaussian sample a reaches the env's box: clip: env and D get a clipped; "
        "tanh: the env gets tanh(a), D sees a and the demonstrations' atanh (docs/imitation.md)",
        choices=("clip", "tanh"))
    policy_ent_coef: float = option(0.0, "entropy bonus of the policy step", check=at_least(0))
    hidden: int = option(100, "width of both hidden layers of every network", check=POSITIVE)
    disc_lr: float | None = option(
        None, "the discriminator's Adam step size; none: the task's (openai/imitation's 0.01, "
        "but halfcheetah, walker2d and humanoid 0.0001: docs/imitation.md)", check=above(0))
    disc_steps: int = option(1, "discriminator Adam steps an iteration", check=POSITIVE)
    disc_ent_coef: float = option(0.001, "the discriminator's entropy bonus", check=at_least(0))
    disc_cvar_grad: str = option(
        "exact", "the discriminator's CVaR term: exact: autodiff of eq. 8's estimator; paper: "
        "Appendix A.1's gradient; authors: the authors' code's term, of the opposite sign "
        "(docs/choices.md); none: left out (an ablation)",
        choices=("exact", "paper", "authors", "none"))
    value_lr: float = option(0.001, "the value function's Adam step size", check=above(0))
    value_steps: int = option(5, "value Adam steps an iteration", check=NON_NEGATIVE)
    checkpoint_every: int = option(50, "iterations between checkpoints (and at the end)",
                                   check=POSITIVE)
    devices: int | None = option(None, "devices a sweep spreads its members over, or a run its "
                                 "envs; none: every visible one (of every process)", check=POSITIVE)
    coordinator: str | None = option(
        None, "HOST:PORT of process 0, for one run or sweep over several processes or hosts "
        "(jax.distributed); auto: jax's detection of a cluster (SLURM, Open MPI, ...); none: "
        "one process")
    num_processes: int | None = option(None, "with coordinator=HOST:PORT: the processes in all",
                                       check=POSITIVE)
    process_id: int | None = option(None, "with coordinator=HOST:PORT: this process's index, "
                                    "0 (the one that writes the run directory) first",
                                    check=NON_NEGATIVE)
    tensorboard: bool = option(True, "also write every iteration's metrics as TensorBoard "
                               "events (out/tensorboard/; tensorboard --logdir out)")
    rollout_stop_early: bool = option(True, "episodes: stop simulating once every episode "
                                      "has ended")
    min_total_sa: int = option(
        50_000, "episodes: episodes back to back in each env until the batch holds at least "
        "this many state-action pairs (openai/imitation's, 50,000 there), every episode whole; "
        "0: one episode an env an iteration", check=NON_NEGATIVE)
    chunk_samples: int = option(
        1 << 20, "discriminator, value and policy passes run over slices of at most this many "
        "samples (whole time steps), bounding their memory; same results up to float sums",
        check=POSITIVE)
    time_slices: int | None = option(
        None, "at least this many slices, so that those past the batch's longest episode are "
        "skipped; none: 10 where episodes end early (hopper, walker2d, humanoid) and the "
        "sampler is episodes, else 1", check=POSITIVE)

    def resolved(self) -> Config:
        """This config with Table 1's presets filled in for the settings left at None."""
        t = envs.task(self.env)
        num_envs = t.num_envs if self.num_envs is None else self.num_envs
        return dataclasses.replace(
            self,
            num_envs=num_envs,
            segment_steps=(-(-t.batch_pairs // num_envs) if self.segment_steps is None
                           else self.segment_steps),
            lambda_cvar=t.lambda_cvar if self.lambda_cvar is None else self.lambda_cvar,
            disc_lr=t.disc_lr if self.disc_lr is None else self.disc_lr,
            iterations=t.iterations if self.iterations is None else self.iterations,
            expert_trajectories=(t.expert_trajectories if self.expert_trajectories is None
                                 else self.expert_trajectories),
            time_slices=((10 if t.falls and self.sampler == "episodes" else 1)
                         if self.time_slices is None else self.time_slices),
        )


def validate(cfg: Config) -> Config:
    """Checks choices, ranges and the settings that exclude each other; raises ConfigError
    naming the key."""
    check(cfg)
    if cfg.coordinator is None and (cfg.num_processes is not None or cfg.process_id is not None):
        raise ConfigError("num_processes: a run over several processes needs coordinator=HOST:PORT")
    if cfg.coordinator not in (None, "auto"):
        if cfg.num_processes is None or cfg.process_id is None:
            raise ConfigError("coordinator: with HOST:PORT, give num_processes= and process_id= "
                              "too (or coordinator=auto on a cluster jax detects)")
        if cfg.process_id >= cfg.num_processes:
            raise ConfigError(f"process_id: {cfg.process_id} is not below "
                              f"num_processes={cfg.num_processes}")
    if cfg.sampler == "segments" and cfg.disc_cvar_grad == "paper":
        raise ConfigError("disc_cvar_grad: 'paper' (Appendix A.1) needs whole trajectories in "
                          "the batch; use sampler=episodes, or disc_cvar_grad=exact")
    return cfg


def parse_overrides(argv: list[str], base: Config = Config()) -> Config:
    """`key=value` strings on top of `base`; raises ConfigError for any bad one. A `variant=`
    among them sets its preset's keys (VARIANTS) but those given beside it."""
    cfg = parse(Config, argv, base)
    given = {a.partition("=")[0] for a in argv}
    if "variant" in given:
        cfg = dataclasses.replace(cfg, **{k: v for k, v in VARIANTS[cfg.variant].items()
                                          if k not in given})
    return validate(cfg)


def help_text(prog: str = "python -m rail_jax.train") -> str:
    return options.help_text(prog, Config, notes="none takes the task's preset (rail_jax.envs."
                             "TASKS, from the paper's Table 1).")


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


# What a run directory's config.json written before a key existed meant by its absence: the
# behaviour of the code then, not today's default (every earlier run sampled whole episodes).
_BEFORE_KEY = {"sampler": "episodes", "segment_steps": None, "expert_subsample": 1,
               "obs_norm": "online", "disc_input_norm": False, "min_total_sa": 0,
               "action_squash": "clip"}


# Where a command ran, not what it trains: config.json records the devices and processes a run
# used, and the launch settings; none is read back, so a resumed run (whose checkpoints move
# between placements) is placed anew.
PLACEMENT = ("devices", "processes", "coordinator", "num_processes", "process_id")


def record(cfg: Config, devices: int, processes: int) -> dict:
    """What config.json holds: every setting, with the device and process counts used."""
    return {**to_dict(cfg), "devices": devices, "processes": processes}


def from_dict(d: dict) -> Config:
    """A config.json's (or sweep.json's) config; its placement is left at the defaults."""
    return validate(Config(**{**_BEFORE_KEY, **{k: v for k, v in d.items()
                                                if k not in PLACEMENT}}))
