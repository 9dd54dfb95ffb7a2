"""experiments/training_tails.py on a synthetic sweep: windows, pairing by seed, ties, errors."""

import json

import numpy as np
import pytest
from experiment_scripts import load

training_tails = load("training_tails")


def _sweep(tmp_path, rail_cvar, iterations=7):
    """Seeds 0–2; GAIL's CVaR is 10 + seed throughout, RAIL's equals it for the first three
    iterations (the weights not yet acting) and then rail_cvar(seed)."""
    members = [{"lambda_cvar": lam, "seed": s} for lam in (0.0, 0.25) for s in range(3)]
    (tmp_path / "sweep.json").write_text(json.dumps({"members": members}))
    for i, m in enumerate(members):
        d = tmp_path / f"member-{i:02d}"
        d.mkdir()
        rows = []
        for it in range(1, iterations + 1):
            c = 10.0 + m["seed"]
            if m["lambda_cvar"] and it > 3:
                c = rail_cvar(m["seed"])
            rows.append({"iteration": it, "train/true_cost_cvar": c, "train/return_mean": -c})
        (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return tmp_path


def test_windows_end_at_the_last_iteration_and_pair_seeds(tmp_path):
    work = _sweep(tmp_path, lambda s: [9.0, 10.0, 13.0][s])
    rows = training_tails.windows(training_tails.load(work), window=2)
    # 7 iterations in windows of 2 ending at 7: 2–3, 4–5, 6–7 (iteration 1 left out)
    assert [(r["first"], r["last"]) for r in rows] == [(2, 3), (4, 5), (6, 7)]
    tie, late = rows[0], rows[2]
    assert tie["rail_lighter_tail"] == tie["rail_heavier_tail"] == 0
    assert tie["sign_test_p"] is None
    # per seed GAIL − RAIL = 1, 1, −1 (seed 0: 10 − 9, seed 1: 11 − 10, seed 2: 12 − 13)
    assert late["rail_lighter_tail"] == 2 and late["rail_heavier_tail"] == 1
    assert late["cvar_gail_minus_rail"]["value"] == pytest.approx(1 / 3)
    assert late["gail"]["cvar"] == pytest.approx(11.0)
    assert late["rail"]["cvar"] == pytest.approx(32 / 3)
    assert late["rail_higher_return"] == 2
    assert late["sign_test_p"] == pytest.approx(1.0)


def test_sign_test_is_two_sided_and_leaves_out_ties():
    assert training_tails.sign_test(np.ones(10)) == pytest.approx(2 / 2**10)
    assert training_tails.sign_test(np.array([1.0] * 10 + [0.0] * 5)) == pytest.approx(2 / 2**10)


def test_main_writes_both_files_and_rejects_bad_input(tmp_path):
    work = tmp_path / "w"
    work.mkdir()
    _sweep(work, lambda s: 5.0)
    out = tmp_path / "tails"
    assert training_tails.main([f"work={work}", "window=3", f"out={out}"]) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert {"commit", "date", "command", "window", "windows"} <= set(summary)
    assert len(summary["windows"]) == 2
    assert "| 5–7 |" in out.with_suffix(".md").read_text()
    assert training_tails.main([f"out={out}"]) == 2
    assert training_tails.main([f"work={work}"]) == 2
    assert training_tails.main([f"work={work}", "window=0", f"out={out}"]) == 2
    assert training_tails.main([f"work={tmp_path / 'none'}", f"out={out}"]) == 2
    assert training_tails.main(["bogus=1"]) == 2
    sweep = json.loads((work / "sweep.json").read_text())
    sweep["members"][-1]["seed"] = 7  # seed 2 has no RAIL twin
    (work / "sweep.json").write_text(json.dumps(sweep))
    assert training_tails.main([f"work={work}", f"out={out}"]) == 2
