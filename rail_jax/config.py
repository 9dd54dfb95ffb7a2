"""Every setting of a run, typed, with defaults; `key=value` overrides from the command line.

Settings left at None take the task's preset from the paper's Table 1 (see rail_jax.envs).
"""

from __future__ import annotations

import dataclasses
import difflib
import typing

from rail_jax import envs


class ConfigError(ValueError):
    """A bad setting; str() is the one-line message the CLIs print after 'error: '."""


@dataclasses.dataclass(frozen=True)
class Config:
    env: str = "reacher"
    lambda_cvar: float | None = None  # None: Table 1 (reacher 0.25, hopper 0.5, ...)
    alpha: float = 0.9
    nu_lr: float = 0.01
    nu_init: float | None = 0.0  # None: VaR_alpha of the first batch's costs R (see README)
    nu_scale_by_lambda: bool = False  # True: the authors' code's ν step, scaled by λ_CVaR
    seed: int = 0
    sampler: str = "segments"  # "segments": envs persist across iterations and step
    # segment_steps each (brax PPO's shape); "episodes": whole episodes, the paper's algorithm
    num_envs: int | None = None  # None: the task's (rail_jax.envs.TASKS)
    segment_steps: int | None = None  # segments: steps of every env an iteration; None: the
    # task's, num_envs x segment_steps >= 50,000 pairs as openai/imitation's min_total_sa
    iterations: int | None = None  # None: Table 1 (reacher 200, humanoid 1500, ...)
    expert: str | None = None  # demonstrations (.npz); None: the env's shipped ones
    expert_trajectories: int | None = None  # None: Table 1 (reacher 18, humanoid 240, ...)
    expert_subsample: int = 20  # every k-th pair of each demonstration from a random offset
    # (openai/imitation's data_subsamp_freq, 20 there); 1: every pair
    obs_norm: str = "expert"  # "expert": the policy's and value's observation statistics are
    # the demonstrations' and stay fixed (openai/imitation's obsnorm_mode=expertdata); "online":
    # running statistics of the policy's own observations
    disc_input_norm: bool = True  # the discriminator standardizes observations and actions by
    # its own running statistics of expert and policy pairs, started from the expert's
    # (openai/imitation's); False: the policy's observation statistics, raw actions
    out: str | None = None  # None: runs/<env>-<time>
    resume: str | None = None  # a run directory to continue from its last checkpoint
    overwrite: bool = False  # out= a directory that holds a run: replace it whole (else refused)
    reward: str = "gail"  # "gail": imitate; "env": TRPO on the true reward (to train experts)
    gamma: float = 0.995
    gae_lambda: float = 0.97
    max_kl: float = 0.01
    cg_damping: float = 0.1
    cg_iters: int = 10
    line_search_steps: int = 10
    policy_std: str = "param"  # "param": a state-independent log-std vector, as the authors'
    # code (openai/imitation's GaussianPolicy) has; "network": the 2·Da outputs the paper's §4
    # describes
    policy_ent_coef: float = 0.0
    hidden: int = 100  # width of both hidden layers of every network
    disc_lr: float = 0.01
    disc_steps: int = 1
    disc_ent_coef: float = 0.001
    disc_cvar_grad: str = "exact"  # "exact": autodiff of the estimator; "paper": Appendix A.1;
    # "none": the discriminator without the CVaR term (an ablation)
    value_lr: float = 0.001
    value_steps: int = 5
    checkpoint_every: int = 50
    rollout_stop_early: bool = True  # stop simulating once every episode has ended
    min_total_sa: int = 50_000  # episodes: episodes back to back in each env until the batch
    # holds at least this many state-action pairs (openai/imitation's, 50,000 there), every
    # episode whole; 0: one episode an env an iteration
    chunk_samples: int = 1 << 20  # discriminator, value and policy passes run over slices of at most
    # this many samples (whole time steps), bounding their memory; same results up to float sums
    time_slices: int | None = None  # at least this many slices, so that those past the batch's
    # longest episode are skipped; None: 10 where episodes end early (hopper, walker2d,
    # humanoid) and the sampler is episodes, else 1 (every step of a segment is valid)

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
            iterations=t.iterations if self.iterations is None else self.iterations,
            expert_trajectories=(t.expert_trajectories if self.expert_trajectories is None
                                 else self.expert_trajectories),
            time_slices=((10 if t.falls and self.sampler == "episodes" else 1)
                         if self.time_slices is None else self.time_slices),
        )


_CHOICES = {
    "env": tuple(envs.TASKS),
    "sampler": ("segments", "episodes"),
    "obs_norm": ("expert", "online"),
    "reward": ("gail", "env"),
    "policy_std": ("network", "param"),
    "disc_cvar_grad": ("exact", "paper", "none"),
}

_RANGES = {  # key: (test, what the value must be)
    "alpha": (lambda v: 0.0 < v < 1.0, "in (0, 1)"),
    "lambda_cvar": (lambda v: v >= 0.0, ">= 0"),
    "gamma": (lambda v: 0.0 < v <= 1.0, "in (0, 1]"),
    "gae_lambda": (lambda v: 0.0 <= v <= 1.0, "in [0, 1]"),
    "nu_lr": (lambda v: v >= 0.0, ">= 0"),
    "max_kl": (lambda v: v > 0.0, "> 0"),
    "cg_damping": (lambda v: v >= 0.0, ">= 0"),
    "policy_ent_coef": (lambda v: v >= 0.0, ">= 0"),
    "disc_lr": (lambda v: v > 0.0, "> 0"),
    "disc_ent_coef": (lambda v: v >= 0.0, ">= 0"),
    "value_lr": (lambda v: v > 0.0, "> 0"),
}
_POSITIVE_INTS = ("num_envs", "segment_steps", "expert_subsample", "iterations",
                  "expert_trajectories", "cg_iters",
                  "line_search_steps", "hidden", "disc_steps", "checkpoint_every", "chunk_samples",
                  "time_slices")
_NON_NEGATIVE_INTS = ("seed", "value_steps", "min_total_sa")


def _fields():
    hints = typing.get_type_hints(Config)
    return {f.name: hints[f.name] for f in dataclasses.fields(Config)}


def _base_type(tp):
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    return (args[0], True) if args else (tp, False)


def _convert(key: str, text: str, tp):
    base, optional = _base_type(tp)
    if optional and text.lower() in ("none", ""):
        return None
    try:
        if base is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "1")
        return base(text)
    except ValueError:
        raise ConfigError(f"{key}: expected {base.__name__}, got {text!r}") from None


def validate(cfg: Config) -> Config:
    """Checks choices and ranges; raises ConfigError naming the key."""
    for key, choices in _CHOICES.items():
        if getattr(cfg, key) not in choices:
            raise ConfigError(f"{key}: must be one of {', '.join(choices)}, got {getattr(cfg, key)!r}")
    for key, (ok, what) in _RANGES.items():
        value = getattr(cfg, key)
        if value is not None and not ok(value):
            raise ConfigError(f"{key}: must be {what}, got {value}")
    for key in _POSITIVE_INTS + _NON_NEGATIVE_INTS:
        value, low = getattr(cfg, key), 1 if key in _POSITIVE_INTS else 0
        if value is not None and value < low:
            raise ConfigError(f"{key}: must be >= {low}, got {value}")
    if cfg.sampler == "segments" and cfg.disc_cvar_grad == "paper":
        raise ConfigError("disc_cvar_grad: 'paper' (Appendix A.1) needs whole trajectories in "
                          "the batch; use sampler=episodes, or disc_cvar_grad=exact")
    return cfg


def parse_overrides(argv: list[str], base: Config = Config()) -> Config:
    """`key=value` strings on top of `base`; raises ConfigError for any bad one."""
    fields, updates = _fields(), {}
    for arg in argv:
        key, sep, text = arg.partition("=")
        if not sep:
            raise ConfigError(f"{arg}: expected key=value")
        if key not in fields:
            near = difflib.get_close_matches(key, fields, n=1, cutoff=0.0)
            raise ConfigError(f"{key}: unknown key; did you mean {near[0]}?")
        updates[key] = _convert(key, text, fields[key])
    return validate(dataclasses.replace(base, **updates))


def parse_tool_args(argv: list[str], defaults: dict, required: str | None = None,
                    modes=("stochastic", "mean")) -> dict:
    """`key=value` args of the small CLIs (demos, evaluate) over string `defaults`; `required`
    must be given and `mode`, where there is one, must be one of `modes`."""
    args = dict(defaults)
    for a in argv:
        k, sep, v = a.partition("=")
        if not sep or k not in args:
            raise ConfigError(f"{k}: unknown key; valid: {', '.join(args)}")
        args[k] = v
    if required is not None and args[required] is None:
        raise ConfigError(f"{required}: required")
    if "mode" in args and args["mode"] not in modes:
        raise ConfigError(f"mode: must be one of {', '.join(modes)}")
    return args


def split_args(argv: list[str], keys: dict) -> tuple[dict, list[str]]:
    """A command's own `key=value` args (those named in `keys`, over its defaults there) apart
    from the rest, which go on to parse_overrides."""
    own, rest = dict(keys), []
    for a in argv:
        k, sep, v = a.partition("=")
        if sep and k in own:
            own[k] = v
        else:
            rest.append(a)
    return own, rest


def tool_int(args: dict, key: str, low: int = 0) -> int:
    """args[key] of a small CLI as an integer >= low; ConfigError naming the key otherwise."""
    try:
        value = int(args[key])
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: expected an integer, got {args[key]!r}") from None
    if value < low:
        raise ConfigError(f"{key}: must be >= {low}, got {value}")
    return value


def help_text(prog: str) -> str:
    lines = [f"usage: python -m {prog} [key=value ...]", "", "keys (default):"]
    for f in dataclasses.fields(Config):
        lines.append(f"  {f.name:<22} {f.default!r}")
    lines.append("")
    lines.append("None takes the task's preset from the paper's Table 1.")
    return "\n".join(lines)


def to_dict(cfg: Config) -> dict:
    return dataclasses.asdict(cfg)


# What a run directory's config.json written before a key existed meant by its absence: the
# behaviour of the code then, not today's default (every earlier run sampled whole episodes).
_BEFORE_KEY = {"sampler": "episodes", "segment_steps": None, "expert_subsample": 1,
               "obs_norm": "online", "disc_input_norm": False, "min_total_sa": 0}


def from_dict(d: dict) -> Config:
    return validate(Config(**{**_BEFORE_KEY, **d}))
