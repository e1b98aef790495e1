"""End to end: `tsymp plan` (a few hundred steps), the config file, and the example's quick mode."""

import json

import pytest
from needs import needs_extra
from scripts import load_script

from planners.cli import main
from planners.plan import load_plan

pytestmark = pytest.mark.usefixtures("jax_compile_cache")



def _tiny_config(tmp_path, suffix=".json"):
    fields = {"hidden": 8, "stages": 2, "adam_steps": 100, "lbfgs_steps": 0, "n_times": 24,
              "latent_grid": 201, "chunk": 50}
    path = tmp_path / f"tiny{suffix}"
    if suffix == ".json":
        path.write_text(json.dumps(fields))
    else:
        path.write_text("[tsympocnet]\n" + "\n".join(f"{k} = {v}" for k, v in fields.items()))
    return path


def test_tsymp_plan_writes_plan_and_metrics(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TSYMP_JAX_CACHE", "0")  # keep the test process's JAX config untouched
    out = tmp_path / "run"
    code = main(["plan", "--scenario", "room_swap", "--agents", "4", "--method", "tsympocnet",
                 "--config", str(_tiny_config(tmp_path, ".toml")), "--out", str(out),
                 "--no-progress", "--seed", "2", "--margin", "0.005"])
    plan = load_plan(out / "plan.npz")
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == (0 if metrics["feasible"] else 3)  # the verdict decides the exit code
    assert metrics == plan.meta.metrics
    assert metrics["iterations"] == 200 and metrics["seed"] == 2
    assert plan.meta.margin == 0.005 and plan.positions.shape == (1001, 4, 2)
    assert plan.meta.config["hidden"] == 8 and plan.meta.preset is None  # a config file
    out = capsys.readouterr().out
    assert "min_pair_clearance" in out and "config " in out and "preset" not in out
    assert "verdict" in out


def test_tsymp_plan_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("TSYMP_JAX_CACHE", "0")
    assert main(["plan", "--scenario", "nowhere", "--out", str(tmp_path)]) == 2
    assert "scenario must be a built-in name" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"hiden": 3}))
    assert main(["plan", "--scenario", "room_swap", "--config", str(bad)]) == 2
    assert "unknown config key(s) ['hiden']" in capsys.readouterr().err
    bad.write_text(json.dumps({"stages": 0}))
    assert main(["plan", "--scenario", "room_swap", "--config", str(bad)]) == 2
    assert "`stages` must be an int >= 1, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["plan", "--scenario", "room_swap", "--method", "sympnet"])


@pytest.mark.slow  # about 17 s; `tsymp plan` and `tsymp demo` run the same pipeline
def test_example_quick_mode(tmp_path, capsys):
    module = load_script("examples/plan_room_swap.py")
    assert module.main(["--quick", "--agents", "4", "--out", str(tmp_path)]) == 0
    assert "room_swap M=4" in capsys.readouterr().out
    assert (tmp_path / "plan.npz").exists()


def test_tsymp_plan_with_the_ipopt_baseline(tmp_path, capsys):
    needs_extra("casadi", "ipopt")
    out = tmp_path / "ipopt"
    code = main(["plan", "--scenario", "single_obstacle", "--method", "ipopt", "--margin",
                 "0.01", "--time-limit", "60", "--out", str(out)])
    assert code == 0
    plan = load_plan(out / "plan.npz")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == plan.meta.metrics and metrics["converged"] is True
    assert plan.meta.planner == "ipopt" and plan.meta.margin == 0.01
    assert plan.meta.config["time_limit"] == 60.0 and plan.meta.preset is None
    assert plan.meta.eps is None  # IPOPT has no penalty schedule
    assert metrics["min_obstacle_clearance"] >= 0.01 - 1e-6
    printed = capsys.readouterr().out
    assert "with ipopt:" in printed and "min_obstacle_clearance" in printed


@pytest.mark.parametrize("flags, refused", [
    (["--preset", "fast"], "--preset"), (["--steps-scale", "0.1"], "--steps-scale"),
    (["--checkpoint"], "--checkpoint"), (["--resume"], "--resume")])
def test_tsymp_plan_refuses_options_the_method_does_not_take(tmp_path, capsys, flags, refused):
    args = ["plan", "--scenario", "single_obstacle", "--method", "ipopt", "--out",
            str(tmp_path), *flags]
    assert main(args) == 2
    assert f"--method ipopt does not take {refused}" in capsys.readouterr().err
    assert not (tmp_path / "plan.npz").exists()


def test_tsymp_plan_refuses_a_time_limit_for_a_network(tmp_path, capsys):
    args = ["plan", "--scenario", "single_obstacle", "--method", "tsympocnet", "--time-limit", "5",
            "--out", str(tmp_path)]
    assert main(args) == 2
    assert "--method tsympocnet does not take --time-limit" in capsys.readouterr().err
