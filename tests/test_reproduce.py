"""experiments/reproduce.py end to end on Reacher at toy scale: a command stopped by
max_seconds, the same command going on, and the table the issue specifies."""

import json
import shutil

import jax
import numpy as np
import pytest
from experiment_scripts import load

from rail_jax import policies, runs
from rail_jax.config import ConfigError
from rail_jax.demonstrations import SHIPPED

reproduce = load("reproduce")
decisive = load("decisive")


def test_reproduce_resumes_then_writes_tables_and_figures(tmp_path, monkeypatch):
    work, out = tmp_path / "work", tmp_path / "out"
    # one whole episode an env an iteration: ν and the trajectory costs move at every one
    argv = ["env=reacher", "seeds=1", "episodes=4", "many=8", "num_envs=4", "segment_steps=50",
            "iterations=2", f"work={work}", f"out={out}"]
    assert reproduce.main(argv + ["max_seconds=0"]) == 0
    assert not (out / "table.json").exists()
    for member in ("member-00", "member-01"):  # GAIL and RAIL, seed 0
        rows = (work / member / "metrics.jsonl").read_text().splitlines()
        assert [json.loads(r)["iteration"] for r in rows] == [1]
    # evaluate=false trains to the end and leaves the evaluation to the same command without it
    assert reproduce.main(argv + ["evaluate=false"]) == 0
    assert not (out / "table.json").exists() and not (work / "eval-cache").exists()
    assert reproduce.main(argv) == 0
    t = json.loads((out / "table.json").read_text())
    for agent in ("expert", "gail", "rail"):
        for k in ("mean_return", "var", "cvar"):
            lo, hi = t[agent][k]["ci95"]
            assert lo <= t[agent][k]["value"] <= hi
    for agent in ("gail", "rail"):
        assert {"rel_var", "rel_cvar"} <= set(t[agent])
    assert {"gr_var", "gr_cvar", "card", "commit", "command", "episodes_8"} <= set(t)
    assert t["seeds"] == [0] and t["episodes"] == 4 and t["iterations"] == 2
    assert t["lambda_cvar"] == 0.25  # Table 1's for Reacher
    assert [seg["iterations"] for seg in t["training"]] == ["1-1", "2-2"]
    assert all({"card", "commit", "date"} <= set(seg) for seg in t["training"])
    assert ["max_seconds=0" in seg["command"] for seg in t["training"]] == [True, False]
    assert "evaluate=false" in t["training"][1]["command"]
    rows = (work / "member-01" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(r)["iteration"] for r in rows] == [1, 2]
    for f in ("table.md", "histogram.png", "training.png"):
        assert (out / f).stat().st_size > 0
    with np.load(out / "returns.npz") as r, np.load(out / "curves.npz") as c:
        assert sorted(r) == ["expert", "gail_seed0", "rail_seed0"] and sorted(c) == sorted(r)[1:]
        assert r["gail_seed0"].shape == (8,) and r["expert"].shape == (8,)
        assert np.array_equal(c["rail_seed0"], [json.loads(x)["train/return_mean"] for x in rows])
    for tab in (t, t["episodes_8"]):
        assert set(tab["per_seed"]) == {"0"}
        assert {"gail", "rail", "gr_var", "gr_cvar"} == set(tab["per_seed"]["0"])
    assert "Per seed" in (out / "table.md").read_text()
    assert [set(e) for e in t["evaluation"]] == [{"card", "jax", "commit", "date"}]
    act = t["cvar_activity"]["0"]  # RAIL's only; ν starts at 0 above every R ≤ 0: no weights yet
    assert act["active_iterations"] == 0 and act["last_active"] is None
    last = json.loads(rows[-1])
    assert act["nu_final"] == last["train/nu"] < 0
    assert act["trajectory_cost_final"] == last["train/gail_cost_mean"]

    # last=2: the episodes of checkpoints 2 and 1 (the one max_seconds left), the latest's
    # rolled out with the seed's own key, as with last=1 (4 episodes each: main compiled that size)
    cfg, ms = runs.parse_sweep([f"resume={work}"])
    member, key = work / "member-01", jax.random.fold_in(jax.random.PRNGKey(12345), 0)
    assert reproduce.last_steps(member, 2) == [2, 1]
    both, = reproduce.returns(cfg, ms, work, [8], SHIPPED / "reacher", last=2)
    latest, = reproduce.returns(cfg, ms, work, [4], SHIPPED / "reacher")
    np.testing.assert_array_equal(both["rail"][0][:4], latest["rail"][0])
    older_key = jax.random.fold_in(key, 1)
    older = policies.returns(policies.load(member, 1), 4, older_key, False)
    np.testing.assert_allclose(both["rail"][0][4:], older, rtol=1e-5)
    assert not np.allclose(older, policies.returns(policies.load(member), 4, older_key, False))
    with pytest.raises(ConfigError, match="holds 2 checkpoints"):
        reproduce.returns(cfg, ms, work, [8], SHIPPED / "reacher", last=3)
    with pytest.raises(ConfigError, match="needs at least as many episodes"):
        reproduce.returns(cfg, ms, work, [1], SHIPPED / "reacher", last=2)
    with pytest.raises(ConfigError, match="no checkpoint of iteration 7"):
        policies.load(member, 7)

    # main's returns, read back from its cache without a rollout, are what a rollout gives
    cache, fresh = work / "eval-cache", reproduce.returns(cfg, ms, work, [4, 8], SHIPPED / "reacher")
    assert len(list(cache.glob("*.npy"))) == 4  # members and expert, at 4 and at 8 episodes
    with monkeypatch.context() as m:
        m.setattr(policies, "returns_of", lambda *a, **k: pytest.fail("rolled out again"))
        again = reproduce.returns(cfg, ms, work, [4, 8], SHIPPED / "reacher", cache=cache)
    for f, a in zip(fresh, again, strict=True):
        np.testing.assert_array_equal(f["expert"], a["expert"])
        for agent in ("gail", "rail"):
            np.testing.assert_array_equal(f[agent][0], a[agent][0])

    # GAIL and RAIL of a seed roll out with the same random numbers: equal policies, equal
    # episodes; a replaced checkpoint is not served the returns cached for the one it replaced
    shutil.rmtree(work / "member-01")
    shutil.copytree(work / "member-00", work / "member-01")
    for c in (None, cache):
        rets, = reproduce.returns(cfg, ms, work, [4], SHIPPED / "reacher", cache=c)
        np.testing.assert_array_equal(rets["gail"][0], rets["rail"][0])
    np.testing.assert_array_equal(rets["gail"][0], fresh[0]["gail"][0])


def test_cached_computes_once_per_key(tmp_path):
    calls, used = [], []
    compute = lambda: calls.append(1) or np.arange(3.0)  # noqa: E731
    for key in ("a", "a", "b"):
        np.testing.assert_array_equal(reproduce.cached(tmp_path, key, compute, used), np.arange(3.0))
    assert len(calls) == 2 and len(used) == 3 and not list(tmp_path.glob("*.tmp.npy"))
    assert used[0]["card"] == jax.devices()[0].device_kind
    assert reproduce.fingerprint("x", 3, [np.ones(2)]) == reproduce.fingerprint("x", 3, [np.ones(2)])
    assert reproduce.fingerprint("x", 3, [np.ones(2)]) != reproduce.fingerprint("x", 3, [np.zeros(2)])
    assert reproduce.fingerprint("x", 3) != reproduce.fingerprint("x", 4)


def test_cvar_activity_counts_iterations_with_weights(tmp_path):
    member = type("Member", (), {})
    ms = []
    for i, (lam, weights) in enumerate(((0.0, [1.0, 1.0, 1.0]), (0.5, [0.0, 2.0, 0.0, 3.0, 0.0]))):
        m = member()
        m.lambda_cvar, m.seed = lam, 7
        ms.append(m)
        (tmp_path / f"member-{i:02d}").mkdir()
        rows = [{"iteration": k + 1, "train/cvar_weight_mean": w, "train/nu": -k,
                 "train/gail_cost_mean": -10.0 * k} for k, w in enumerate(weights)]
        (tmp_path / f"member-{i:02d}" / "metrics.jsonl").write_text(
            "".join(json.dumps(r) + "\n" for r in rows))
    assert reproduce.cvar_activity(tmp_path, ms) == {"7": {
        "active_iterations": 2, "last_active": 4, "nu_final": -4, "trajectory_cost_final": -40.0}}


def test_table_summarizes_gr_across_seeds():
    rng = np.random.default_rng(0)
    rets = {"expert": rng.normal(-4, 1, 60),
            "gail": {s: rng.normal(-9, 3, 30) for s in (0, 1, 2)},
            "rail": {s: rng.normal(-9 + s, 3, 30) for s in (0, 1, 2)}}
    t = reproduce.table(rets, 0.9)
    for k in ("gr_var", "gr_cvar"):
        per = [t["per_seed"][s][k]["value"] for s in ("0", "1", "2")]
        a = t["across_seeds"][k]
        assert a["value"] == pytest.approx(np.mean(per)) and a["runs"] == 3
        assert a["positive"] == sum(p > 0 for p in per)
    md = reproduce.markdown("reacher", t, t, 30, 30, {})
    assert "Across seeds" in md and f"({t['across_seeds']['gr_cvar']['positive']} of 3)" in md
    one = reproduce.table({**rets, "gail": {0: rets["gail"][0]}, "rail": {0: rets["rail"][0]}}, 0.9)
    assert "across_seeds" not in one


@pytest.mark.parametrize("args, match", [
    (["episodes=2", "last=3"], "last=3 needs at least as many episodes"),
    (["many=2", "last=3"], "last=3 needs at least as many episodes"),
    (["evaluate=no"], "evaluate: expected true or false"),
    (["variants=paper,authors", "variant=authors"], "variant: give variants= .* or variant=, not both"),
    (["variants=paper,theirs"], "variants: must be one of paper, authors"),
])
def test_main_refuses_bad_arguments_before_training(tmp_path, monkeypatch, args, match):
    monkeypatch.setattr(reproduce.runs, "train_sweep", lambda *a, **kw: pytest.fail("trained"))
    with pytest.raises(ConfigError, match=match):
        reproduce.main(["env=reacher", f"work={tmp_path / 'w'}", f"out={tmp_path / 'o'}", *args])


def test_variants_train_as_arms_beside_gail_each_tabled_against_it_then_combined(tmp_path):
    """GAIL, rail-paper and rail-authors of two seeds in one sweep. In two iterations neither
    variant's ν (0, and the authors' draw in [0, 1)) has come down to any R < 0, so the CVaR
    term has acted on nothing and every RAIL member must still be its GAIL twin: equal
    policies, rolled out with the same random numbers, give GR exactly 0 in both arms. A second
    batch of the same experiment (seeds 2 and 3) and experiments/decisive.py then table all four
    seeds per arm, with Holm over both arms."""
    work, out = tmp_path / "work", tmp_path / "out"
    assert reproduce.main(["env=reacher", "seeds=2", "episodes=4", "many=4", "num_envs=4",
                           "segment_steps=50", "iterations=2", "variants=paper,authors",
                           f"work={work}", f"out={out}"]) == 0
    members = json.loads((work / "sweep.json").read_text())["members"]
    assert [(m["lambda_cvar"], m["variant"]) for m in members] == [
        (0.0, "paper")] * 2 + [(0.25, "paper")] * 2 + [(0.25, "authors")] * 2
    t = json.loads((out / "table.json").read_text())
    assert set(t["arms"]) == {"rail-paper", "rail-authors"} and "gr_cvar" not in t
    for which, arm in t["arms"].items():
        assert set(arm["per_seed"]) == {"0", "1"} and arm["cvar_activity"].keys() == {"0", "1"}
        assert all(a["active_iterations"] == 0 for a in arm["cvar_activity"].values())
        for s in ("0", "1"):
            assert arm["per_seed"][s]["gr_cvar"]["value"] == 0.0, (which, s)
        assert arm["across_seeds"]["gr_cvar"]["p_wilcoxon"] == 1.0  # no non-zero seed
    md = (out / "table.md").read_text()
    assert "reacher, rail-paper against GAIL" in md and "reacher, rail-authors against GAIL" in md
    # a second batch of the same experiment on seed 2, then issue 78's combination of both
    res = tmp_path / "decisive"
    res.mkdir()
    out.rename(res / "batch-a")
    assert reproduce.main(["env=reacher", "seeds=2", "seed=2", "episodes=4", "many=4", "num_envs=4",
                           "segment_steps=50", "iterations=2", "variants=paper,authors",
                           f"work={tmp_path / 'work-b'}", f"out={res / 'batch-b'}"]) == 0
    assert decisive.main([f"results={res}"]) == 0
    c = json.loads((res / "reacher.json").read_text())
    assert c["seeds"] == [0, 1, 2, 3] and c["batches"] == ["batch-a", "batch-b"]
    assert set(c["arms"]) == {"rail-paper", "rail-authors"} and c["episodes"] == 4
    b = json.loads((res / "batch-b" / "table.json").read_text())
    for which, arm in c["arms"].items():
        two = b["arms"][which]["episodes_4"]["per_seed"]["2"]
        assert arm["per_seed"]["2"]["gail"]["cvar"] == two["gail"]["cvar"]["value"]
        assert arm["per_seed"]["2"]["mean_return_change"] == 0.0  # the twins are still equal
        assert arm["across_seeds"]["gr_cvar"]["runs"] == 4 and arm["gr_cvar_zero_seeds"] == 4
        assert arm["across_seeds"]["gr_cvar"]["p_wilcoxon"] == 1.0
    fam = json.loads((res / "family.json").read_text())
    assert fam["tests"] == ["reacher/rail-authors", "reacher/rail-paper"]
    assert fam["p_wilcoxon"]["holm"] == {k: 1.0 for k in fam["tests"]}
    md = (res / "reacher.md").read_text()
    assert md.count("\n| 2 | ") == 2 and "## rail-authors" in md and "4 exactly 0" in md
    assert all((res / f"reacher-{f}.png").stat().st_size > 0 for f in ("histogram", "convergence"))
    # refused: batches of another experiment, shared seeds, a batch without its episodes
    t = json.loads((res / "batch-b" / "table.json").read_text())
    for bad in ({**t, "config": {**t["config"], "iterations": 3}}, {**t, "seeds": [1]}):
        (res / "batch-b" / "table.json").write_text(json.dumps(bad))
        assert decisive.main([f"results={res}"]) == 2
    (res / "batch-b" / "table.json").write_text(json.dumps(t))
    (res / "batch-b" / "returns.npz").unlink()
    assert decisive.main([f"results={res}"]) == 2
    assert decisive.main([f"results={tmp_path / 'nothing'}"]) == 2
