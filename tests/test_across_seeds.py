"""experiments/across_seeds.py on synthetic tables: the largest episode count, seeds counted."""

import importlib.util
import json
from pathlib import Path

import pytest

spec = importlib.util.spec_from_file_location(
    "across_seeds", Path(__file__).parents[1] / "experiments" / "across_seeds.py")
across_seeds = importlib.util.module_from_spec(spec)
spec.loader.exec_module(across_seeds)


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
