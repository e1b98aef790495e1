"""The any-scenario corpus: deterministic, equal to the saved file, every scenario valid."""

import json

import numpy as np
import pytest

from planners.selection import prove_infeasible
from tests.scripts import load_script
from tsymp_env.geometry import clearances_numpy

corpus = load_script("benchmarks/any_scenario.py")
ENTRIES = corpus.load_corpus()


def test_the_corpus_covers_what_the_benchmark_promises():
    scenarios = [s for _, s in ENTRIES]
    assert len(scenarios) >= 40
    assert {s.dim for s in scenarios} == {2, 3}
    assert min(s.n_agents for s in scenarios) == 2 and max(s.n_agents for s in scenarios) == 32
    drags = [s.drag for s in scenarios]
    assert min(drags) == 0 and max(drags) == 2
    assert any(s.velocity_cost == 0 for s in scenarios)
    assert any(s.velocity_cost > 0 for s in scenarios)
    kinds = {type(o).__name__ for s in scenarios for o in s.obstacles}
    assert kinds == {"Circle", "Segment", "Box"}
    assert any(s.room is None for s in scenarios) and any(s.room is not None for s in scenarios)
    assert any(np.any(s.start_velocities != 0) for s in scenarios)
    assert all(5 <= s.horizon <= 15 for s in scenarios)
    assert len({s.name for s in scenarios}) == len(scenarios)


def test_the_generator_is_deterministic():
    a = corpus.corpus_json(corpus.generate_corpus(seed=3, n=4))
    assert a == corpus.corpus_json(corpus.generate_corpus(seed=3, n=4))
    assert a != corpus.corpus_json(corpus.generate_corpus(seed=4, n=4))


@pytest.mark.parametrize("k", [0, 5, 8, 46, 47])
def test_saved_entries_equal_the_generators_output(k):
    saved = json.loads(open(corpus.CORPUS, encoding="utf-8").read())
    assert saved["seed"] == 0 and saved["format"] == corpus.CORPUS_FORMAT
    n = len(saved["scenarios"])
    assert saved["scenarios"][k] == corpus.generate_entry(0, k, corpus.corpus_family(k, n))


@pytest.mark.slow
def test_the_saved_corpus_equals_the_generators_output():
    with open(corpus.CORPUS, encoding="utf-8") as f:
        assert f.read() == corpus.corpus_json(corpus.generate_corpus(seed=0))


@pytest.mark.parametrize("k", range(len(ENTRIES)))
def test_every_scenario_validates(k):
    entry, scenario = ENTRIES[k]  # loaded by Scenario.from_dict
    assert scenario.name == entry["scenario"]["name"]
    for points in (scenario.starts, scenario.goals):  # at least 2 radii clear
        c = clearances_numpy(points, scenario.geometry(), 2 * scenario.radius)
        assert all(v.size == 0 or v.min() >= 0 for v in (c["pairs"], c["obstacles"], c["walls"]))
    proofs = prove_infeasible(scenario)
    if entry["expect_infeasible"]:
        assert proofs and all(p.kind == "disconnected" for p in proofs)
        assert proofs[0].message.startswith(f"drone {proofs[0].drone} cannot reach its goal")
    else:
        assert proofs == []


def test_bad_corpus_input_errors(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"format": "other", "scenarios": []}))
    with pytest.raises(ValueError, match="`format` must be 'tsymp-scenario-corpus'"):
        corpus.load_corpus(str(path))
    with pytest.raises(ValueError, match="`n` must be an int >= 3, got 2"):
        corpus.generate_corpus(n=2)
    with pytest.raises(ValueError, match=r"`k` must be in \[0, 48\), got 48"):
        corpus.corpus_family(48)


def test_run_one_verifies_the_plan_and_the_table_compares_with_ipopt(monkeypatch):
    import planners.registry
    from tests.plan_helpers import CubicPlanner

    monkeypatch.setattr(planners.registry, "make_planner", lambda name, **kw: CubicPlanner(201))
    entry, scenario = next((e, s) for e, s in ENTRIES if e["family"] == "open_swap"
                           and not np.any(s.start_velocities))
    row = corpus.run_one("auto", scenario, time_limit=10.0)
    # Drones swapping to their antipodes on rest-to-rest straight lines meet at the origin.
    assert row["feasible"] is False and "overlap" in row["failures"]
    assert row["attempts"] == 1 and row["cost_true"] > 0
    rows = [{**row, "method": m, "scenario": "s", "dim": 3, "n_agents": 2, "feasible": True,
             "cost_true": c} for m, c in (("ipopt", 2.0), ("auto", 2.1))]
    table = corpus.format_table(rows)
    assert "| s | 3 | 2 | auto | yes | 2.1 | 1.050 |" in table
