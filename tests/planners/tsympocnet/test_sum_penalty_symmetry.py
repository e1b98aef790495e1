"""Four drones round the circle under the cut-off "sum" penalty (issue #3).

Under "sum" every drone feels its own constraints at the full eps, so while every pair
is beyond the cut-off the four-drone problem separates into four single-drone ones:
the rotated single-drone validation is exact at the SAME eps (not eps/4, the share of
the published max penalty's four-way tie; see tests/test_four_agent_validation.py).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scripts import load_script

from planners.validation import symmetry
from planners.validation.rotated import quarter_turn_of, single_agent_scenario
from planners.validation.symmetry import rotated_eps_scales
from tsymp_env.builtins import make_scenario


def _benchmark():
    return load_script("benchmarks/reproduce_paper.py")


def _fields(cutoff: float, share: float):
    """The four-drone field at a rotated state and the rotated single-drone field at eps*share."""
    import jax
    import jax.numpy as jnp

    from planners.problem import ControlProblem

    four = make_scenario("four_agents")
    r = quarter_turn_of(four)
    with jax.enable_x64(True):
        p4 = ControlProblem.from_scenario(four, penalty_kind="sum", cutoff=cutoff)
        p1 = ControlProblem.from_scenario(single_agent_scenario(four), penalty_kind="sum",
                                          cutoff=cutoff)
        # 0.019 from the circle (inside the cut-off); neighbours 0.21 apart, opposite 0.34.
        w, v = np.array([0.15, 0.16]), np.array([0.1, -0.05])
        pw, pv = np.array([0.3, -0.2]), np.array([0.05, 0.02])
        rot = [np.linalg.matrix_power(r, i) for i in range(4)]

        def spread(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return np.concatenate([np.concatenate([m @ a for m in rot]),
                                   np.concatenate([m @ b for m in rot])])

        x4 = spread(w, v)
        h_pairs = np.asarray(jax.jit(p4.constraints)(jnp.asarray(x4)))[-6:]
        eps, l = 4.096e-4, 4.096e-4
        # jitted: one compilation each, not one per operation
        dx4, dp4 = (np.asarray(a) for a in jax.jit(p4.hamiltonian_vector_field)(
            jnp.asarray(x4), jnp.asarray(spread(pw, pv)), eps, l))
        dx1, dp1 = (np.asarray(a) for a in jax.jit(p1.hamiltonian_vector_field)(
            jnp.asarray(np.concatenate([w, v])), jnp.asarray(np.concatenate([pw, pv])),
            eps * share, l))
    return h_pairs, (dx4, dp4), (spread(dx1[:2], dx1[2:]), spread(dp1[:2], dp1[2:]))


@pytest.mark.parametrize("cutoff, share, matches", [
    (0.1, 1.0, True),    # pairs beyond the cut-off: separates, exact at the same eps
    (0.1, 0.25, False),  # eps/4 (the max penalty's tie share) is the wrong problem here
    (0.3, 1.0, False),   # neighbours (0.21) inside the cut-off: pair forces, no separation
])
def test_sum_penalty_separates_at_the_same_eps(cutoff: float, share: float,
                                               matches: bool) -> None:
    h_pairs, (dx4, dp4), (want_x, want_p) = _fields(cutoff, share)
    assert (np.min(h_pairs) > cutoff) == (cutoff == 0.1)  # the pair h are the last six
    np.testing.assert_allclose(dx4, want_x, atol=1e-14)  # dx does not see the penalty
    assert np.allclose(dp4, want_p, rtol=0, atol=1e-12) == matches
    if not matches:
        assert np.max(np.abs(dp4 - want_p)) > 1e-6  # a real difference, not round-off


def test_benchmark_four_config_overrides_and_eps_rule() -> None:
    rp = _benchmark()
    overrides = {"penalty": "sum", "penalty_cutoff": 0.1}
    args = rp.parse_args(["--parts", "four", "--scale", "0.05", "--four-config",
                          json.dumps(overrides), "--four-key", "four_agents_sum"])
    cfg = rp.four_config(args)
    base = rp.circle_config("four_agents", args)
    assert (cfg.penalty, cfg.penalty_cutoff) == ("sum", 0.1)
    assert cfg.replace(penalty="max").to_dict() == base.to_dict()  # nothing else changed
    assert cfg.warmup and cfg.adam_steps == base.adam_steps
    assert all(l < cfg.penalty_cutoff for _, l in cfg.schedule())
    assert list(rotated_eps_scales(cfg)) == [1.0]  # eps, not eps/4, under "sum"
    assert list(rotated_eps_scales(base)) == [1.0, 0.25]
    assert rp.commands_key("four", args) == "four_agents_sum"
    plain = rp.parse_args(["--parts", "four"])
    assert plain.four_key == "four_agents" and rp.commands_key("four", plain) == "four"
    assert rp.four_config(plain).to_dict() == rp.circle_config("four_agents", plain).to_dict()


@pytest.mark.parametrize("argv, match", [
    (["--four-config", '{"penalty": "sum"}'], "--four-key"),
    (["--four-config", '[1]', "--four-key", "k"], "JSON object"),
    (["--four-config", "{penalty", "--four-key", "k"], "JSON object"),
    (["--four-config", "{}", "--four-key", "room_swap"], "another part"),
])
def test_benchmark_rejects_bad_four_options(argv: list[str], match: str, capsys) -> None:
    rp = _benchmark()
    with pytest.raises(SystemExit):
        rp.parse_args(["--parts", "four", *argv])
    assert match in capsys.readouterr().err


def test_benchmark_rejects_unknown_or_invalid_overrides() -> None:
    rp = _benchmark()
    args = rp.parse_args(["--parts", "four", "--four-config", '{"bogus": 1}',
                          "--four-key", "k"])
    with pytest.raises(ValueError, match="bogus"):
        rp.four_config(args)
    args = rp.parse_args(["--parts", "four", "--four-config",
                          '{"penalty": "sum", "penalty_cutoff": 0.0005}', "--four-key", "k"])
    with pytest.raises(ValueError, match="penalty_cutoff"):  # not above every stage's l
        rp.four_config(args)


def test_four_part_with_overrides_writes_its_own_key(monkeypatch: pytest.MonkeyPatch,
                                                     tmp_path) -> None:
    """A --four-config run saves under --four-key, with its overrides, the eps it used
    for the rotated check, and leaves the published-config rows and their command alone."""
    from types import SimpleNamespace

    from planners.guesses.closed_form import cubic_plan

    rp = _benchmark()
    out = tmp_path / "results.json"
    out.write_text(json.dumps({"four_agents": {"runs": [{"seed": 0, "cost": 0.59}]},
                               "commands": {"four": "published-config command"}}))
    plan = cubic_plan(make_scenario("four_agents"), 11)
    metrics = {**plan.meta.metrics, "cost": 0.55, "min_pair_clearance": 0.18,
               "runtime_s": 1.0, "iterations": 10}
    plan = plan._replace(meta=plan.meta.replace(metrics=metrics))
    seen_cfg, seen_scales = [], []

    def run_plan(scenario, method, cfg, seed):
        seen_cfg.append(cfg)
        return plan, 1.0

    def validate_by_rotation(p, *, eps_scale):
        seen_scales.append(eps_scale)
        return SimpleNamespace(converged=True, max_position_gap=5e-3, agent_gaps=np.zeros(4),
                               plan_asymmetry=0.0, segments=1, residual_norm=1e-8,
                               initial_residual_norm=1e-3, iterations=3, eps=4e-4 * eps_scale,
                               l=4e-4, single_cost=0.13, runtime_s=0.1, message="ok")

    monkeypatch.setattr(rp, "run_plan", run_plan)
    monkeypatch.setattr(symmetry, "validate_by_rotation", validate_by_rotation)
    rp.main(["--parts", "four", "--four-seeds", "2", "--seed-start", "3", "--scale", "0.05",
             "--no-shoot-four", "--four-config", '{"penalty": "sum", "penalty_cutoff": 0.1}',
             "--four-key", "four_agents_sum", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert saved["four_agents"] == {"runs": [{"seed": 0, "cost": 0.59}]}
    assert saved["commands"]["four"] == "published-config command"
    assert "--four-config" in saved["commands"]["four_agents_sum"]["command"]
    part = saved["four_agents_sum"]
    assert [r["seed"] for r in part["runs"]] == [3, 4] and part["of"] == 2
    assert part["rotated_shooting_agrees"] == {"eps_x1": 2}
    assert seen_scales == [1.0, 1.0] and all(c.penalty == "sum" for c in seen_cfg)
    row = part["runs"][0]
    assert row["config_overrides"] == {"penalty": "sum", "penalty_cutoff": 0.1}
    assert row["config"]["penalty"] == "sum" and row["penalty"] == "sum"
    assert row["rotated_exact_key"] == "eps_x1"
    assert row["rotated_shooting"]["eps_x1"]["eps_scale"] == 1.0
    assert "exact" in row["rotated_shooting"]["eps_x1"]["eps_meaning"]
    assert row["pairs_beyond_cutoff"] == (row["min_pair_constraint"] > 0.1)
