"""What a new user meets first: missing extras, `--version`, object-array plan files, MPE2's
renamed module. Missing modules are simulated (``sys.modules[name] = None`` makes every
import of `name` fail), so the tests run on a full install as well as on a core one."""

import importlib
import importlib.metadata
import re
import sys
import tomllib
import types
from pathlib import Path

import gymnasium
import jax
import numpy as np
import pytest
from needs import needs_extra
from scripts import load_script

import planners.commands.compare
import planners.commands.demo
import planners.commands.evaluate
import planners.commands.plan
import planners.commands.rollout
import planners.rl.train
from planners import extras
from planners.cli import main
from planners.extras import EXTRAS, MissingExtraError, missing_extra, require_extra
from planners.guesses.closed_form import cubic_plan
from planners.plan import load_plan, save_plan
from tsymp_env.builtins import make_scenario

ROOT = Path(__file__).resolve().parents[2]


def _normalized(name: str) -> str:  # PEP 503: case and runs of -_. do not matter
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirement_name(spec: str) -> str:
    return _normalized(re.match(r"[A-Za-z0-9._-]+", spec).group(0))


def _hide(monkeypatch, *modules):
    for name in modules:
        monkeypatch.setitem(sys.modules, name, None)


def _only_missing(monkeypatch, hidden):
    """Every module of every extra imports (as on a full install) except `hidden`."""
    def import_module(name):
        if name.split(".")[0] == hidden:
            raise ModuleNotFoundError(f"No module named {hidden!r}", name=hidden)
        return types.ModuleType(name)

    monkeypatch.setattr(extras, "import_module", import_module)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err.strip()


# ---------------------------------------------------------------- the table of extras
def test_extras_table_is_pyprojects():
    with open(ROOT / "pyproject.toml", "rb") as f:
        declared = tomllib.load(f)["project"]["optional-dependencies"]
    assert {extra: sorted(_requirement_name(spec) for spec in specs)
            for extra, specs in declared.items()} == \
        {extra: sorted(_normalized(dist) for dist, _ in pairs) for extra, pairs in EXTRAS.items()}


@pytest.mark.parametrize(("extra", "module"),
                         [(extra, module) for extra, pairs in EXTRAS.items()
                          for _, module in pairs])
def test_require_extra_names_the_extra_and_the_command(monkeypatch, extra, module):
    _only_missing(monkeypatch, module)  # the rest of the extra present, installed or not
    with pytest.raises(MissingExtraError) as info:
        require_extra(extra)
    assert str(info.value) == (f"needs the {extra!r} extra ({module} is not installed): "
                               f"pip install 'tsymp[{extra}]'")
    assert info.value.extra == extra and info.value.module == module
    assert isinstance(info.value, ImportError)  # callers that catch ImportError still do
    with pytest.raises(MissingExtraError, match=rf"^the thing needs the {extra!r} extra"):
        require_extra(extra, module, feature="the thing")


def test_require_extra_imports_the_named_modules_or_all(monkeypatch):
    imported = []
    monkeypatch.setattr(extras, "import_module", imported.append)
    require_extra("rl")
    assert imported == ["stable_baselines3", "supersuit", "torch"]
    imported.clear()
    require_extra("render", "matplotlib.pyplot")  # a submodule of one of the extra's
    assert imported == ["matplotlib.pyplot"]


def test_require_extra_refuses_unknown_extras_and_foreign_modules():
    with pytest.raises(ValueError, match=r"`extra` must be one of \[.*'rl'.*\], got 'gpu'"):
        require_extra("gpu")
    with pytest.raises(ValueError, match=r"module 'torch' is not part of the 'render' extra; "
                                         r"its modules are \['imageio', 'matplotlib'\]"):
        require_extra("render", "torch")


def test_missing_extra_follows_the_causes():
    try:
        try:
            raise ModuleNotFoundError("No module named 'imageio'", name="imageio")
        except ImportError as inner:
            raise ImportError("save_trajectory_gif needs imageio") from inner
    except ImportError as outer:
        found = missing_extra(outer)
    assert found is not None and (found.extra, found.module) == ("render", "imageio")
    assert missing_extra(ModuleNotFoundError("No module named 'torch._C'", name="torch._C")
                         ).extra == "rl"
    assert missing_extra(ModuleNotFoundError("No module named 'nothere'", name="nothere")) is None
    assert missing_extra(ValueError("not an import")) is None


# ---------------------------------------------------------------- every command
def _forbid(monkeypatch, target, name):
    def started(*args, **kwargs):
        raise AssertionError(f"{name} started before the check of the extra")

    monkeypatch.setattr(target, name, started)


@pytest.fixture
def no_work(monkeypatch):
    """Makes every command fail loudly if its work starts (the checks must come first)."""
    monkeypatch.setenv("TSYMP_JAX_CACHE", "0")
    for module, name in ((planners.commands.plan, "make_planner"),
                         (planners.commands.demo, "make_planner"),
                         (planners.commands.rollout, "rollout"),
                         (planners.commands.evaluate, "load_plan"),
                         (planners.commands.compare, "compare_methods"),
                         (planners.rl.train, "train_rl")):
        _forbid(monkeypatch, module, name)


RL = "needs the 'rl' extra ({} is not installed): pip install 'tsymp[rl]'"
RENDER = "needs the 'render' extra ({} is not installed): pip install 'tsymp[render]'"
IPOPT = "needs the 'ipopt' extra (casadi is not installed): pip install 'tsymp[ipopt]'"


@pytest.mark.parametrize(("argv", "hidden", "line"), [
    (["train-rl", "--scenario", "single_obstacle", "--algo", "ppo"], "stable_baselines3",
     "tsymp train-rl: " + RL.format("stable_baselines3")),
    (["train-rl", "--scenario", "single_obstacle", "--algo", "sac"], "torch",
     "tsymp train-rl: " + RL.format("torch")),
    (["train-rl", "--scenario", "single_obstacle", "--algo", "ppo"], "matplotlib",
     "tsymp train-rl: " + RENDER.format("matplotlib")),
    (["plan", "--scenario", "room_swap", "--gif"], "imageio",
     "tsymp plan: --gif " + RENDER.format("imageio")),
    (["plan", "--scenario", "room_swap", "--method", "ipopt"], "casadi",
     "tsymp plan: --method ipopt " + IPOPT),
    (["demo"], "imageio", "tsymp demo: --gif " + RENDER.format("imageio")),
    (["rollout", "--scenario", "room_swap", "--gif", "x.gif"], "imageio",
     "tsymp rollout: --gif " + RENDER.format("imageio")),
    (["evaluate", "--plan", "p.npz", "--gif", "x.gif"], "imageio",
     "tsymp evaluate: --gif " + RENDER.format("imageio")),
    (["evaluate", "--model", "run"], "stable_baselines3",
     "tsymp evaluate: --model " + RL.format("stable_baselines3")),
    (["evaluate", "--plan", "p.npz", "--policy", "replan", "--replanner", "ipopt"], "casadi",
     "tsymp evaluate: --replanner ipopt " + IPOPT),
    (["compare", "--scenario", "room_swap", "--plan", "p.npz"], "matplotlib",
     "tsymp compare: the bar chart compare.png " + RENDER.format("matplotlib")),
    (["compare", "--scenario", "room_swap", "--model", "run"], "torch",
     "tsymp compare: --model " + RL.format("torch")),
])
def test_a_command_without_its_extra_says_so_in_one_line(monkeypatch, capsys, no_work, argv,
                                                         hidden, line):
    _only_missing(monkeypatch, hidden)
    assert main(argv) == 2
    assert _error_line(capsys) == line


def test_the_checks_pass_with_the_extras_installed(monkeypatch, capsys, no_work):
    _only_missing(monkeypatch, "none of them")
    with pytest.raises(AssertionError, match="make_planner started"):
        main(["plan", "--scenario", "room_swap", "--gif", "--method", "ipopt"])
    with pytest.raises(AssertionError, match="train_rl started"):
        main(["train-rl", "--scenario", "single_obstacle", "--algo", "ppo"])


def test_an_unchecked_import_of_an_extra_is_the_same_one_line(monkeypatch, capsys):
    def rollout(*args, **kwargs):
        import casadi  # noqa: F401

    _hide(monkeypatch, "casadi")
    monkeypatch.setattr(planners.commands.rollout, "rollout", rollout)
    assert main(["rollout", "--scenario", "single_obstacle"]) == 2
    assert _error_line(capsys) == "tsymp rollout: " + IPOPT


def test_an_import_error_of_no_extra_is_not_hidden(monkeypatch):
    def rollout(*args, **kwargs):
        raise ModuleNotFoundError("No module named 'nothere'", name="nothere")

    monkeypatch.setattr(planners.commands.rollout, "rollout", rollout)
    with pytest.raises(ModuleNotFoundError, match="nothere"):
        main(["rollout", "--scenario", "single_obstacle"])


def test_train_rl_checks_before_training(monkeypatch, tmp_path):
    _only_missing(monkeypatch, "matplotlib")
    monkeypatch.setattr(planners.rl.train, "_make_vec_env", lambda *a: pytest.fail("trained"))
    with pytest.raises(MissingExtraError, match=r"needs the 'render' extra \(matplotlib is "
                                                r"not installed\)"):
        planners.rl.train.train_rl(make_scenario("single_obstacle"), algo="ppo", timesteps=10,
                                   out_dir=tmp_path)


# ---------------------------------------------------------------- tsymp --version
def test_version_names_tsymp_jax_backend_and_devices(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"tsymp {importlib.metadata.version('tsymp')}"
    assert f"jax {jax.__version__}" in out and f"backend {jax.default_backend()}" in out
    for device in jax.devices():
        assert f"{device.platform}:{device.id} ({device.device_kind})" in out


def test_version_without_metadata_or_backend(monkeypatch, capsys):
    def no_metadata(name):
        raise importlib.metadata.PackageNotFoundError(name)

    def no_backend():
        raise RuntimeError("Unknown backend: 'cuda' requested")

    monkeypatch.setattr(importlib.metadata, "version", no_metadata)
    monkeypatch.setattr(jax, "devices", no_backend)
    with pytest.raises(SystemExit):
        main(["--version"])
    out = capsys.readouterr().out
    assert out.startswith("tsymp unknown (not installed")
    assert "jax backend unavailable: Unknown backend: 'cuda' requested" in out


# ---------------------------------------------------------------- plan files
@pytest.mark.parametrize("key", ["meta", "positions"])
def test_an_object_array_in_a_plan_file_is_a_bad_plan(tmp_path, capsys, key):
    path = tmp_path / "plan.npz"
    save_plan(cubic_plan(make_scenario("single_obstacle"), 11), path)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays[key] = np.array({"format": "tsymp-plan"}, dtype=object)
    np.savez(path, **arrays)  # np.savez pickles object arrays
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: not a valid tsymp plan: "
                                         rf"`{key}` is an object array"):
        load_plan(path)
    assert main(["evaluate", "--plan", str(path), "--episodes", "1"]) == 2
    assert _error_line(capsys).startswith(f"tsymp evaluate: error: {path}: not a valid tsymp "
                                          f"plan: `{key}` is an object array")


# ---------------------------------------------------------------- MPE2's two names
def _mpe2(monkeypatch, *names):
    package = types.ModuleType("mpe2")
    package.__path__ = []  # a package holding only the fake modules below
    monkeypatch.setitem(sys.modules, "mpe2", package)
    for name in ("simple_spread_v3", "simple_spread_v4"):
        monkeypatch.delitem(sys.modules, f"mpe2.{name}", raising=False)
    modules = {}
    for name in names:
        module = types.ModuleType(f"mpe2.{name}")
        monkeypatch.setitem(sys.modules, module.__name__, module)
        modules[name] = module
    return modules


@pytest.mark.parametrize(("present", "chosen"), [
    (("simple_spread_v4",), "simple_spread_v4"),  # mpe2 1.2
    (("simple_spread_v3",), "simple_spread_v3"),  # mpe2 1.1
    (("simple_spread_v3", "simple_spread_v4"), "simple_spread_v4"),
])
def test_env_throughput_finds_simple_spread_under_either_name(monkeypatch, present, chosen):
    bench = load_script("benchmarks/env_throughput.py")
    modules = _mpe2(monkeypatch, *present)
    assert bench.simple_spread() is modules[chosen]


def test_env_throughput_without_mpe2_skips_it(monkeypatch):
    bench = load_script("benchmarks/env_throughput.py")
    _hide(monkeypatch, "mpe2")
    assert bench.simple_spread() is None and bench.bench_mpe(10, 5) is None


class _ParallelEnv:
    """The parts of a PettingZoo parallel env that the benchmark's timing loop uses."""

    def __init__(self, n, max_cycles):
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.max_cycles, self.agents, self.t = max_cycles, [], 0

    def action_space(self, agent):
        return gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, seed=None):
        self.agents, self.t = list(self.possible_agents), 0

    def step(self, actions):
        assert set(actions) == set(self.agents)
        self.t += 1
        if self.t >= self.max_cycles:
            self.agents = []


def test_env_throughput_times_the_module_it_found(monkeypatch):
    bench = load_script("benchmarks/env_throughput.py")
    calls = []

    def parallel_env(**kwargs):
        calls.append(kwargs)
        return _ParallelEnv(kwargs["N"], kwargs["max_cycles"])

    _mpe2(monkeypatch, "simple_spread_v4")["simple_spread_v4"].parallel_env = parallel_env
    row = bench.bench_mpe(3, 10)
    assert calls == [{"N": 3, "continuous_actions": True, "max_cycles": 25}]
    assert row["module"] == "mpe2.simple_spread_v4" and row["agents"] == 3
    assert row["agent_steps_per_s"] > 0


# ---------------------------------------------------------------- --gif paths
def test_rollout_gif_must_be_a_gif(capsys):
    with pytest.raises(SystemExit) as info:
        main(["rollout", "--scenario", "single_obstacle", "--gif", "out.png"])
    assert info.value.code == 2
    assert "--gif must be a path ending in .gif, got 'out.png'" in capsys.readouterr().err


def test_rollout_gif_into_a_new_directory(tmp_path, capsys):
    needs_extra("imageio", "render")
    path = tmp_path / "new" / "dir" / "r.gif"
    assert main(["rollout", "--scenario", "single_obstacle", "--steps", "3", "--gif",
                 str(path)]) == 0
    assert path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert f"wrote {path}" in capsys.readouterr().out


def test_evaluate_refuses_a_bad_latency_budget(capsys):
    with pytest.raises(SystemExit) as info:
        main(["evaluate", "--plan", "p.npz", "--policy", "replan",
              "--replan-latency-budget", "0"])
    assert info.value.code == 2
    assert ("--replan-latency-budget: must be 'none' or seconds > 0, got '0'"
            in capsys.readouterr().err)
