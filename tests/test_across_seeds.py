"""experiments/across_seeds.py on synthetic tables: the largest episode count, seeds counted."""

import json

import numpy as np
import pytest
from experiment_scripts import load

across_seeds = load("across_seeds")


def _tab(per_seed_cvar, shift=0.0):
    def gr(v):
        return {"value": v, "ci95": [v - 1, v + 1]}
    return {"gr_var": gr(shift), "gr_cvar": gr(shift),
            "per_seed": {str(s): {"gr_var": gr(v / 2), "gr_cvar": gr(v)}
                         for s, v in enumerate(per_seed_cvar)}}


def test_reads_the_largest_episode_count_and_skips_single_seed_runs(tmp_path):
    res = tmp_path / "results"
    for name, seeds in (("task-a", [0, 1, 2]), ("task-b", [0])):
        (res / name).mkdir(parents=True)
        (res / name / "table.json").write_text(json.dumps({
            "seeds": seeds, "num_envs": 32, "training": [{"card": "cpu"}, {"card": "H100"}],
            # "episodes_50" sorts after "episodes_1000" as text: the number must decide
            "episodes_50": _tab([99.0] * len(seeds)),
            "episodes_1000": _tab([-3.0, 6.0, 9.0][:len(seeds)], 4.0)}))
    out = tmp_path / "summary"
    assert across_seeds.main([f"results={res}", f"out={out}"]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert {"commit", "date", "command"} <= set(summary)
    rows = summary["runs"]
    assert set(rows) == {"task-a"}
    a = rows["task-a"]
    assert a["episodes"] == 1000 and a["trained_on"] == ["H100", "cpu"]
    assert a["across_seeds"]["gr_cvar"]["value"] == pytest.approx(4.0)
    assert a["across_seeds"]["gr_cvar"]["positive"] == 2
    assert a["across_seeds"]["gr_var"]["value"] == pytest.approx(2.0)
    assert a["pooled"]["gr_cvar"]["value"] == 4.0
    assert "| task-a |" in out.with_suffix(".md").read_text()
    assert across_seeds.main([f"results={tmp_path / 'none'}", f"out={out}"]) == 2
    assert across_seeds.main(["bogus=1"]) == 2


def _experiment(seeds, cvar, iterations=1000, seed=0):
    return {"seeds": seeds, "num_envs": 64, "training": [{"card": "cpu"}],
            "evaluated_iterations": [iterations - 50, iterations],
            "config": {"env": "reacher", "iterations": iterations, "seed": seed,
                       "out": f"runs/{seed}", "resume": None},
            "episodes_1000": _tab(cvar)}


def _write(res, tables):
    for name, t in tables.items():
        (res / name).mkdir(parents=True)
        (res / name / "table.json").write_text(json.dumps(t))


def test_join_takes_the_interval_over_both_tables_seeds(tmp_path):
    res = tmp_path / "results"
    tables = {"first": _experiment([0, 1], [-10.0, 30.0]),
              "again": _experiment([2, 3, 4], [20.0, 40.0, 0.0], seed=2),
              "longer": _experiment([5, 6], [1.0, 2.0], iterations=1500, seed=5),
              "same-seeds": _experiment([0, 1], [1.0, 2.0])}
    _write(res, tables)
    out = tmp_path / "summary"
    assert across_seeds.main([f"results={res}", f"out={out}", "join=first+again"]) == 0
    row = json.loads(out.with_suffix(".json").read_text())["runs"]["first+again"]
    assert row["seeds"] == [0, 1, 2, 3, 4] and row["pooled"] is None
    assert row["per_seed"]["gr_cvar"] == [-10.0, 30.0, 20.0, 40.0, 0.0]
    both = across_seeds.report.across_runs([-10.0, 30.0, 20.0, 40.0, 0.0])
    assert row["across_seeds"]["gr_cvar"] == both
    assert row["across_seeds"]["gr_var"]["value"] == pytest.approx(8.0)
    assert "| first+again | cpu | 64 | 1,000 | 5 | – |" in out.with_suffix(".md").read_text()
    # another experiment, shared seeds, a missing table or one name alone is refused
    for bad in ("first+longer", "first+same-seeds", "first+nothing", "first"):
        assert across_seeds.main([f"results={res}", f"out={out}", f"join={bad}"]) == 2


def _rejected_by_holm(ps: dict, level: float) -> set:
    """Holm's procedure itself: reject the k-th smallest p while it is at most level/(m-k+1)."""
    out = set()
    for k, name in enumerate(sorted(ps, key=ps.get)):
        if ps[name] > level / (len(ps) - k):
            break
        out.add(name)
    return out


def test_holm_adjusted_p_is_the_level_at_which_the_procedure_rejects():
    assert across_seeds.holm({"a": 0.01, "b": 0.04, "c": 0.03}) == pytest.approx(
        {"a": 0.03, "b": 0.06, "c": 0.06})
    rng = np.random.default_rng(0)
    for _ in range(50):
        ps = dict(zip("abcd", rng.uniform(0, 0.2, 4) ** 2, strict=True))
        adj = across_seeds.holm(ps)
        for level in np.linspace(0.001, 0.2, 60):
            assert {n for n, p in adj.items() if p <= level} == _rejected_by_holm(ps, level)


def test_holm_rows_adjust_the_named_tasks_primary_tests(tmp_path):
    res = tmp_path / "results"
    tables = {"task-a": _experiment([0, 1, 2, 3, 4, 5], [5.0, 9.0, 12.0, 3.0, 8.0, 1.0]),
              "task-b": _experiment([0, 1, 2], [-5.0, 2.0, -1.0]),
              "task-c": _experiment([0, 1], [1.0, 2.0])}
    _write(res, tables)
    out = tmp_path / "summary"
    assert across_seeds.main([f"results={res}", f"out={out}", "holm=task-a,task-b"]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    h, rows = summary["holm"], summary["runs"]
    assert h["runs"] == ["task-a", "task-b"]
    for test in ("p_wilcoxon", "p_t"):
        raw = {n: rows[n]["across_seeds"]["gr_cvar"][test] for n in h["runs"]}
        assert h[test] == across_seeds.holm(raw)
        assert all(h[test][n] >= raw[n] for n in raw)
    assert "| task-a |" in out.with_suffix(".md").read_text().split("Holm-adjusted")[1]
    for bad in ("task-a", "task-a,nothing"):
        assert across_seeds.main([f"results={res}", f"out={out}", f"holm={bad}"]) == 2


def test_a_table_of_several_rail_arms_gives_a_row_per_arm_for_holm(tmp_path):
    """reproduce.py variants=paper,authors writes one table with each arm under `arms`: each
    arm is a row of its own (NAME/ARM) with the sweep's seeds, envs and cards."""
    res = tmp_path / "results"
    both = _experiment([0, 1, 2], [])
    del both["episodes_1000"]
    both["arms"] = {"rail-paper": {"episodes_1000": _tab([1.0, 2.0, 3.0])},
                    "rail-authors": {"episodes_1000": _tab([-4.0, 5.0, 8.0])}}
    _write(res, {"walker2d": both, "hopper": _experiment([0, 1], [1.0, 2.0])})
    out = tmp_path / "summary"
    assert across_seeds.main([f"results={res}", f"out={out}",
                              "holm=walker2d/rail-paper,walker2d/rail-authors,hopper"]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    rows = summary["runs"]
    assert set(rows) == {"walker2d/rail-paper", "walker2d/rail-authors", "hopper"}
    assert rows["walker2d/rail-paper"]["per_seed"]["gr_cvar"] == [1.0, 2.0, 3.0]
    assert rows["walker2d/rail-authors"]["per_seed"]["gr_cvar"] == [-4.0, 5.0, 8.0]
    assert rows["walker2d/rail-authors"]["seeds"] == [0, 1, 2]
    assert rows["walker2d/rail-authors"]["num_envs"] == 64
    assert summary["holm"]["runs"] == ["walker2d/rail-paper", "walker2d/rail-authors", "hopper"]
    assert "over 3 rows" in out.with_suffix(".md").read_text()
    assert across_seeds.main([f"results={res}", f"out={out}", "holm=walker2d,hopper"]) == 2
