"""Does the default imitator imitate? GAIL and RAIL (Table 1's λ) × seeds as one vmapped sweep,
evaluated on 1,000 stochastic episodes each; optionally one plain `rail_jax.train` run timed from
its command's start, and brax's PPO on the true reward as the anchor. Writes
OUT/NAME.json (the keys issue 73 lists), OUT/NAME.png and the seed-0 policies as run
directories OUT/NAME/gail/ and OUT/NAME/rail/ (policy and normalizers only).

    python experiments/imitation.py env=hopper [seeds=3] [parts=members,evaluate,single,ppo] \
        [max_seconds=S] [episodes=1000] [out=experiments/results/imitation] [work=DIR] \
        [key=value ...]

Other key=value pairs are rail_jax.train's settings (iterations=..., num_envs=...). The parts
write OUT/NAME.json as each ends, and `members` keeps every member's policy (seed 0 at
OUT/NAME/gail/ and OUT/NAME/rail/, other seeds under OUT/NAME/seeds/), so `parts=evaluate`
(or `single`, `ppo`) in a later command adds to what an earlier one left. With work=DIR a
members or ppo command that stopped early is continued by the same command again.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rail_jax import checkpoint, demonstrations, envs, expert, learner, options, policies, provenance, runs
from rail_jax.compile_cache import enable as enable_compile_cache
from rail_jax.config import Config, ConfigError, parse_overrides, to_dict
from rail_jax.members import Member
from rail_jax.options import at_least, option
from rail_jax.rundir import RunStopped


@dataclasses.dataclass(frozen=True)
class Args:
    seeds: int = option(3, "seeds of GAIL and of RAIL", check=at_least(1))
    parts: tuple[str, ...] = option(("members", "evaluate", "single", "ppo"), "what to run",
                                    choices=("members", "evaluate", "single", "ppo"))
    max_seconds: float | None = option(None, "stop the sweep (and PPO) after this many seconds")
    episodes: int = option(1000, "evaluation episodes of each member", check=at_least(2))
    out: str = option("experiments/results/imitation", "the results folder")
    work: str | None = option(
        None, "the sweep's working folder; none: a temporary one, gone at the end. Given, a "
        "members command stopped early (max_seconds, Ctrl-C, a time limit's SIGINT) leaves a "
        "resumable sweep there, and the same command again continues it")


EXPERTS = Path(__file__).parent / "results" / "experts.json"


def expert_reference(cfg: Config, meta: dict) -> tuple[float, str]:
    """The return the imitators are measured against, and what it is: the shipped expert's
    mean over its 2,048 stochastic evaluation episodes (experiments/experts_report.py), where
    it has one; else the demonstrations' mean, a noisier figure (Walker2d's 25: 4,511 against
    its expert's 3,843, as 10 of them fall)."""
    if cfg.expert is None and EXPERTS.exists():
        many = json.loads(EXPERTS.read_text()).get(cfg.env, {}).get("many")
        if many:
            return float(many["stochastic"]["mean_return"]), \
                f"the shipped expert over {many['episodes']} stochastic episodes ({EXPERTS.name})"
    return float(meta["expert_return_mean"]), "the demonstrations' mean return"


def goal(task: str, expert: float) -> float:
    """The return issue 73 asks for: 90 % of the expert's, within 1.0 of it on Reacher."""
    return expert - 1.0 if task == "reacher" else 0.9 * expert


def curve(run_dir: Path) -> list[list[float]]:
    rows = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [[r["iteration"], r["train/wall_s"], r["train/env_steps"], r["train/return_mean"]]
            for r in rows]


def first_reaching(points: list[list[float]], target: float) -> float | None:
    """Wall seconds of the first point whose training return reaches `target` (NaN-free)."""
    return next((p[1] for p in points if p[3] == p[3] and p[3] >= target), None)


def evaluate(run_dirs: list[Path], episodes: int, seed: int = 1234):
    """Mean true return and a 95 % normal interval of each run's last policy."""
    agents = [policies.load(d) for d in run_dirs]
    keys = [jax.random.PRNGKey(seed + i) for i in range(len(agents))]
    out = []
    for r in policies.returns_of(agents, episodes, keys, deterministic=False):
        out.append((float(r.mean()), float(1.96 * r.std(ddof=1) / np.sqrt(len(r)))))
    return out


def strip(cfg: Config, src: Path, dst: Path) -> None:
    """A run directory that policies.load reads, with what acting needs: the policy and the
    normalizers; the rest of the state is zeroed (it compresses to nothing)."""
    env = envs.make(cfg.env)
    like = jax.eval_shape(lambda: learner.init_state(cfg, env, jax.random.PRNGKey(0)))
    state = checkpoint.restore(src, like)
    keep = {"policy", "norm", "disc_norm", "hp", "nu", "iteration", "env_steps"}
    state = state.replace(**{f.name: jax.tree.map(jnp.zeros_like, getattr(state, f.name))
                             for f in dataclasses.fields(state) if f.name not in keep})
    dst.mkdir(parents=True, exist_ok=True)
    (dst / "config.json").write_text(json.dumps(to_dict(cfg), indent=2))
    with checkpoint.manager(dst) as mngr:
        checkpoint.save(mngr, int(state.iteration), state)


def policy_dir(out: Path, task: str, algorithm: str, seed: int) -> Path:
    """Where a member's policy is kept: seed 0 where issue 73 asks for it, the rest beside."""
    return out / task / algorithm if seed == 0 else out / task / "seeds" / f"{algorithm}-{seed}"


def members_part(cfg: Config, seeds: int, max_seconds, expert_return: float,
                 work: Path, out: Path) -> list[dict]:
    """GAIL and RAIL x seeds as one sweep, continued if `work` holds it already; each member's
    curve, and its policy kept."""
    ms = ([Member(0.0, cfg.alpha, s) for s in range(seeds)]
          + [Member(cfg.lambda_cvar, cfg.alpha, s) for s in range(seeds)])
    sweep = work / "sweep"
    scfg = dataclasses.replace(cfg, out=str(sweep))
    if (sweep / "sweep.json").exists():
        scfg, held = runs.resumed_sweep(str(sweep), [])
        if held != ms or dataclasses.replace(scfg, out=None, resume=None) != cfg:
            raise ConfigError(f"work: {sweep} holds another sweep (other members or settings); "
                              f"give another work= folder")
    runs.train_sweep(scfg, ms, max_seconds=max_seconds, command=" ".join(sys.argv))
    rows = []
    for i, m in enumerate(ms):
        d = work / "sweep" / f"member-{i:02d}"
        c = curve(d)
        alg = "gail" if m.lambda_cvar == 0 else "rail"
        rows.append(dict(algorithm=alg, seed=m.seed, lambda_cvar=m.lambda_cvar, mean_return=None,
                         ci95=None, wall_s=c[-1][1], iterations=c[-1][0],
                         time_to_90_s=first_reaching(c, goal(cfg.env, expert_return)), curve=c))
        mcfg = dataclasses.replace(cfg, lambda_cvar=m.lambda_cvar, seed=m.seed, out=None)
        strip(mcfg, d, policy_dir(out, cfg.env, alg, m.seed))
    return rows


def evaluate_part(task: str, members: list[dict], episodes: int, out: Path) -> None:
    """Each member's final mean return over `episodes` stochastic episodes, filled in."""
    scores = evaluate([policy_dir(out, task, m["algorithm"], m["seed"]) for m in members], episodes)
    for m, (mean, ci) in zip(members, scores, strict=True):
        m.update(mean_return=mean, ci95=ci)


def single_part(cfg: Config, argv: list[str], episodes: int, work: Path) -> dict:
    """One GAIL run alone, as a user runs it, timed from the command's start."""
    run_dir = work / "single"
    shutil.rmtree(run_dir, ignore_errors=True)  # a kept work folder's earlier single run
    cmd = [sys.executable, "-m", "rail_jax.train", f"env={cfg.env}", "lambda_cvar=0",
           f"out={run_dir}", *argv]
    t0 = time.time()
    subprocess.run(cmd, check=True)
    wall = time.time() - t0
    (mean, ci), = evaluate([run_dir], episodes)
    return dict(algorithm="gail", seed=0, wall_s=wall, mean_return=mean, ci95=ci,
                command=" ".join(["python -m rail_jax.train", *cmd[3:-1 - len(argv)], *argv]),
                curve=curve(run_dir))


def ppo_part(task: str, target: float, goal_return: float, max_seconds, work: Path) -> dict:
    """brax's PPO on the true reward (`rail_jax.expert`, in work/ppo, so that the same command
    continues it where one command is too short): its wall seconds, compile and evaluations
    included and summed over the commands, to `target` (the imitators' return) and to
    `goal_return` (issue 73's goal), each its first evaluation there. It stops once both are
    reached, at `max_seconds` (the first evaluation past them), or at brax's published steps."""
    out = work / "ppo"

    def curve() -> list[list[float]]:
        path = out / "metrics.jsonl"
        rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
        return [[r["env_steps"], r["wall_s"], r.get("eval/episode_reward", np.nan)] for r in rows]

    def reached() -> bool:
        points = curve()
        return bool(points) and max(p[2] for p in points) >= max(target, goal_return)

    if not reached():
        expert.train(task, out, max_seconds=max_seconds, stop=reached,
                     command="rail_jax.expert.train (experiments/imitation.py parts=ppo)")
    points = curve()

    def first_at(value):
        step, wall, _ = next((p for p in points if p[2] >= value), (None, None, None))
        return step, wall

    (steps, wall), (goal_steps, goal_wall) = first_at(target), first_at(goal_return)
    segments = json.loads((out / "expert.json").read_text())["segments"]
    return {"return": target, "wall_s": wall, "steps": steps, "goal_return": goal_return,
            "goal_wall_s": goal_wall, "goal_steps": goal_steps, "commands": len(segments),
            "cards": sorted({g["card"] for g in segments}), "curve": points}


def plot(path: Path, result: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    colors = {"gail": "tab:blue", "rail": "tab:red"}
    for m in result.get("members", []):
        c = np.array(m["curve"], dtype=float)
        ax.plot(c[:, 1], c[:, 3], color=colors[m["algorithm"]], alpha=0.7,
                label=f"{m['algorithm'].upper()}" if m["seed"] == 0 else None)
    if result.get("ppo"):
        c = np.array(result["ppo"]["curve"], dtype=float)
        if len(c):
            ax.plot(c[:, 1], c[:, 2], color="tab:green", label="PPO (true reward)")
    ax.axhline(result["expert_return"], color="k", ls="--", lw=1, label="expert")
    ax.set(xlabel="wall-clock (s)", ylabel="mean return", title=result["task"])
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str]) -> int:
    if options.wants_help(argv):
        print(options.help_text("python experiments/imitation.py", Args, Config))
        return 0
    enable_compile_cache()
    own, rest = options.split(argv, Args)
    try:
        tool = dataclasses.asdict(options.parse(Args, own))
        cfg = parse_overrides(rest).resolved()
        path = Path(cfg.expert) if cfg.expert else demonstrations.shipped_path(cfg.env)
        _, meta = demonstrations.load(path)
    except (ConfigError, demonstrations.DemoError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    passed = [a for a in rest if not a.startswith("env=")]
    expert_return, expert_of = expert_reference(cfg, meta)
    parts, max_seconds = tool["parts"], tool["max_seconds"]
    out = Path(tool["out"])
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{cfg.env}.json"
    if "members" not in parts and "evaluate" in parts and not path.exists():
        print(f"error: parts=evaluate: no {path} to evaluate; parts=members trains its members",
              file=sys.stderr)
        return 2
    started = provenance.record(" ".join(["python experiments/imitation.py", *argv]))
    if "members" in parts or not path.exists():
        result = {"task": cfg.env, "expert_return": expert_return, "expert_return_of": expert_of,
                  "goal_return": goal(cfg.env, expert_return), "card": started["card"],
                  "commit": started["commit"], "command": started["command"],
                  "date": started["date"], "config": to_dict(dataclasses.replace(cfg, out=None))}
    else:  # a later command adds its parts to what the members' command left
        result = json.loads(path.read_text())
        result.setdefault("later_commands", []).append(
            {k: started[k] for k in ("command", "commit", "card", "date")})

    def save() -> None:
        path.write_text(json.dumps(result, indent=1))
        plot(out / f"{cfg.env}.png", result)

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tool["work"] or tmp)
        if "members" in parts:
            try:
                result["members"] = members_part(cfg, tool["seeds"], max_seconds, expert_return,
                                                 work, out)
            except ConfigError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            except RunStopped as e:
                again = "the same command continues it" if tool["work"] else \
                    "its temporary folder is gone; give work=DIR to keep a stopped sweep"
                print(f"{e}\n{again}", file=sys.stderr)
                return e.code
            save()
        if "evaluate" in parts and result.get("members"):
            evaluate_part(cfg.env, result["members"], tool["episodes"], out)
            save()
        if "single" in parts:
            result["single_run"] = single_part(cfg, passed, tool["episodes"], work)
            save()
        if "ppo" in parts:
            gail = [m["mean_return"] for m in result.get("members", [])
                    if m["algorithm"] == "gail" and m["mean_return"] is not None]
            target = float(np.mean(gail)) if gail else goal(cfg.env, expert_return)
            result["ppo"] = ppo_part(cfg.env, target, goal(cfg.env, expert_return), max_seconds,
                                     work)
            save()
    for m in result.get("members", []):
        score = "not evaluated" if m["mean_return"] is None else \
            f"{m['mean_return']:.1f} ± {m['ci95']:.1f}"
        print(f"{m['algorithm']} seed {m['seed']}: {score} (expert {expert_return:.1f}) in "
              f"{m['wall_s']:.0f} s, {m['iterations']} iterations; to goal {m['time_to_90_s']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
