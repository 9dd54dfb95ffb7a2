import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from rail_jax import demonstrations, evaluate, metrics, policies, report

EXPERT = str(demonstrations.SHIPPED / "reacher")


def test_report_point_estimates_and_intervals():
    rng = np.random.default_rng(0)
    agents = {"expert": rng.normal(-7, 2, 50), "gail": rng.normal(-15, 6, 50), "run": rng.normal(-12, 3, 50)}
    rep = report.report(agents, alpha=0.9, n_boot=500, seed=1)
    for name, r in agents.items():
        var, cvar = metrics.var_cvar(-r, 0.9)
        assert rep[name]["mean_return"]["value"] == pytest.approx(r.mean())
        assert rep[name]["var"]["value"] == pytest.approx(var)
        assert rep[name]["cvar"]["value"] == pytest.approx(cvar)
        for k in ("mean_return", "var", "cvar"):
            lo, hi = rep[name][k]["ci95"]
            assert lo <= rep[name][k]["value"] <= hi and lo < hi
    ev, gv, rv = (metrics.var_cvar(-agents[n], 0.9)[0] for n in ("expert", "gail", "run"))
    gr = metrics.gain_in_reliability(metrics.relative(rv, ev), metrics.relative(gv, ev))
    assert rep["gr_var"]["value"] == pytest.approx(gr)
    assert "rel_var" not in rep["expert"]


def test_paired_agents_are_resampled_together():
    rng = np.random.default_rng(0)
    agents = {"expert": rng.normal(-7, 2, 40), "gail": rng.normal(-15, 6, 40)}
    agents["run"] = agents["gail"].copy()
    paired = report.report(agents, n_boot=300, paired=("gail", "run"))
    alone = report.report(agents, n_boot=300)
    assert paired["gr_cvar"]["ci95"] == [0.0, 0.0] and paired["gr_var"]["ci95"] == [0.0, 0.0]
    lo, hi = alone["gr_cvar"]["ci95"]
    assert lo < 0 < hi
    with pytest.raises(ValueError, match="equal episode counts"):
        report.report({**agents, "run": agents["gail"][:30]}, paired=("gail", "run"))


def test_reports_against_one_expert_resample_it_once(monkeypatch):
    rng = np.random.default_rng(0)
    expert = rng.normal(-7, 2, 400)
    seeds = [{"expert": expert, "gail": rng.normal(-15, 6, 40), "run": rng.normal(-12, 3, 40)}
             for _ in range(3)]
    fresh = []
    for agents in seeds:
        report._FIRST.clear()
        fresh.append(report.report(agents, n_boot=300, paired=("gail", "run")))
    calls = []
    real = report.replicates
    monkeypatch.setattr(report, "replicates", lambda r, *a: calls.append(len(r)) or real(r, *a))
    report._FIRST.clear()
    kept = [report.report(agents, n_boot=300, paired=("gail", "run")) for agents in seeds]
    # bit for bit what drawing the expert's resamples anew gives, the later draws included
    assert json.dumps(kept) == json.dumps(fresh)
    assert calls == [400, 40, 40, 40, 40, 40, 40]
    other = report.report({**seeds[0], "expert": expert + 1.0}, n_boot=300, paired=("gail", "run"))
    assert calls[-3:] == [400, 40, 40]
    assert other["expert"]["mean_return"]["value"] == pytest.approx(expert.mean() + 1.0)


def test_episode_returns_in_chunks_are_reproducible():
    agent = policies.load(EXPERT)
    key = jax.random.PRNGKey(3)
    a = policies.returns(agent, 10, key, False, chunk=4)
    b = policies.returns(agent, 10, key, False, chunk=4)
    assert a.shape == (10,) and np.array_equal(a, b)
    assert -20 < a.mean() < -3  # the shipped expert's return is about -4


def test_agents_of_one_arch_share_a_compiled_rollout_but_not_their_params():
    expert = policies.load(EXPERT)
    scaled = expert._replace(params=jax.tree.map(
        lambda x: x * 1.5 if jnp.issubdtype(x.dtype, jnp.floating) else x, expert.params))
    key = jax.random.PRNGKey(4)
    a = policies.returns(expert, 6, key, True)
    compiled = len(policies._ROLLOUTS)
    b = policies.returns(scaled, 6, key, True)
    assert len(policies._ROLLOUTS) == compiled  # the second agent reused the first's program
    assert not np.allclose(a, b)  # ... with its own parameters
    policies._ROLLOUTS.clear()
    assert np.array_equal(policies.returns(scaled, 6, key, True), b)


def test_agents_rolled_out_side_by_side_score_as_they_do_alone():
    expert = policies.load(EXPERT)
    scale = lambda c: expert._replace(params=jax.tree.map(  # noqa: E731
        lambda x: x * c if jnp.issubdtype(x.dtype, jnp.floating) else x, expert.params))
    agents, keys = [expert, scale(1.5), expert], [jax.random.PRNGKey(k) for k in (5, 5, 6)]
    # 6 episodes in chunks of 4, two agents a call: two chunks, and a last group padded
    together = policies.returns_of(agents, 6, keys, False, chunk=4, batch=8)
    for agent, key, r in zip(agents, keys, together, strict=True):
        assert r.shape == (6,)
        np.testing.assert_allclose(r, policies.returns(agent, 6, key, False, chunk=4), rtol=1e-5)
    assert not np.allclose(together[0], together[1])
    assert not np.allclose(together[0], together[2])
    np.testing.assert_array_equal(policies.returns_of(agents[:1] * 2, 6, keys[:1] * 2, False,
                                                      chunk=4, batch=8)[1], together[0])
    with pytest.raises(ValueError, match="one arch"):
        policies.returns_of([expert, expert._replace(arch=("other",))], 6, keys[:2], False)


def test_cli_against_itself_gives_zero_relative_risk(tmp_path, capsys):
    out = tmp_path / "eval.json"
    args = [f"run={EXPERT}", "episodes=20", f"gail={EXPERT}", f"out={out}"]
    assert evaluate.main(args) == 0
    rep = json.loads(out.read_text())
    assert rep["run"]["rel_var"]["value"] == 0 and rep["gr_cvar"]["value"] == 0
    assert rep["gr_cvar"]["ci95"] == [0.0, 0.0]  # the same policy on the same random numbers
    assert rep["config"]["episodes"] == 20
    assert "gr_var" in capsys.readouterr().out


@pytest.mark.parametrize("args, msg", [
    ([], "run: required"),
    ([f"run={EXPERT}", "mode=greedy"], "mode: must be"),
    ([f"run={EXPERT}", "episodes=1"], "episodes: must be"),
    (["run=/nonexistent"], "cannot read"),
    ([f"run={EXPERT}", "epsiodes=5"], "epsiodes: unknown key"),
])
def test_cli_errors(capsys, args, msg):
    assert evaluate.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and msg in err


def test_across_runs_is_the_student_t_interval_over_seeds():
    a = report.across_runs([1.0, 2.0, 3.0])
    # by hand: mean 2, sample std 1, t_0.975 with 2 degrees of freedom 4.3027
    assert a["value"] == pytest.approx(2.0) and a["std"] == pytest.approx(1.0)
    np.testing.assert_allclose(a["ci95"], [2 - 4.302653 / np.sqrt(3), 2 + 4.302653 / np.sqrt(3)],
                               rtol=1e-6)
    assert (a["runs"], a["positive"]) == (3, 3)
    b = report.across_runs([-5.0, 1.0, 7.0, 9.0])
    assert b["positive"] == 3 and b["ci95"][0] < 0 < b["ci95"][1]
    with pytest.raises(ValueError, match="at least 2 runs"):
        report.across_runs([4.0])


def test_across_runs_one_sided_p_values_match_exact_references():
    x = np.array([-5.0, 1.0, 7.0, 9.0, 3.0, -2.0, 11.0])
    # the signed-rank statistic's exact null distribution: every sign pattern of the ranks
    ranks = np.argsort(np.argsort(np.abs(x))) + 1.0
    observed = ranks[x > 0].sum()
    signs = np.array(list(itertools.product([0, 1], repeat=len(x))))
    expected_w = np.mean(signs @ ranks >= observed)
    # t by hand: mean / (s / sqrt n) against Student's t with n - 1 degrees of freedom
    t = x.mean() / (x.std(ddof=1) / np.sqrt(len(x)))
    expected_t = 1 - scipy.stats.t.cdf(t, len(x) - 1)
    a = report.across_runs(x)
    assert a["p_wilcoxon"] == pytest.approx(expected_w) and a["p_t"] == pytest.approx(expected_t)
    # one-sided: the mirror image is the other tail; a zero run is dropped from the ranks
    mirror = np.mean(signs @ ranks >= ranks.sum() - observed)
    assert report.across_runs(-x)["p_wilcoxon"] == pytest.approx(mirror) and mirror > 0.5
    assert report.across_runs([0.0, *x])["p_wilcoxon"] == pytest.approx(expected_w)
    assert report.across_runs([0.0, 0.0])["p_wilcoxon"] == 1.0
    assert report.across_runs([0.0, 0.0])["p_t"] == 1.0 and report.across_runs([2.0, 2.0])["p_t"] == 0.0
