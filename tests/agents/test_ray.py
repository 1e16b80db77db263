"""Scaling out with Ray: fan-out equals the serial results, RLlib runs, sweeps.

Every test that needs Ray shares one local instance (2 CPUs) started by the
``ray_local`` fixture and shut down after the module; they are kept in one
xdist group so that a parallel run starts it once.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from crane_env.util import raytools as _ray

TRANSPORT = "crane_env/CraneTransport-v0"
DAMPING = "crane_env/CraneSwayDamping-v0"
ray_group = pytest.mark.xdist_group("ray")


# ------------------------------------------------------------ no Ray needed
@ray_group  # first in the group: before this worker starts Ray (sys.modules is patched)
def test_require_ray_gives_the_install_hint(monkeypatch):
    for mod in [m for m in sys.modules if m == "ray" or m.startswith("ray.")]:
        monkeypatch.delitem(sys.modules, mod)
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if not installed
    with pytest.raises(ImportError, match=r"pip install 'crane-env\[ray\]'"):
        _ray.require_ray("the test", "ray.tune")
    from agents import evaluate

    # the command lines turn it into one line and exit status 2
    assert evaluate.main(["--policies", "trapezoid", "--episodes", "1", "--ray", "local"]) == 2
    import crane_env.cli as cli
    assert cli.main(["identify", "nowhere", "--ray", "auto"]) == 2


def test_set_overrides_and_values():
    from agents.runs import apply_overrides, parse_value

    hp = {"learning_rate": 3e-4, "policy_kwargs": {"net_arch": [128, 128]}}
    out = apply_overrides(hp, ["learning_rate:1e-4", "policy_kwargs.net_arch:[64, 64]",
                               "n_epochs:5"])  # fmt: skip
    assert out == {"learning_rate": 1e-4, "policy_kwargs": {"net_arch": [64, 64]}, "n_epochs": 5}
    assert hp["policy_kwargs"]["net_arch"] == [128, 128]  # not changed in place
    with pytest.raises(ValueError, match="not a block"):
        apply_overrides(hp, ["learning_rate.x:1"])
    with pytest.raises(ValueError, match="key:value"):
        apply_overrides(hp, ["learning_rate"])
    assert parse_value("1e-4") == 1e-4 and parse_value("abc") == "abc" and parse_value("3") == 3


def test_sweep_configurations():
    from agents import sweep

    ap = sweep.build_parser()
    args = ap.parse_args(["--grid", "learning_rate", "1e-4", "3e-4", "--grid", "n_epochs", "5",
                          "10", "--seeds", "0", "1"])  # fmt: skip
    configs = sweep.build_configs(args)
    assert len(configs) == 4 and {"learning_rate": 1e-4, "n_epochs": 10} in configs
    args = ap.parse_args(["--random", "lr", "loguniform", "1e-5", "1e-3", "--random", "n",
                          "choice", "5", "10", "--num-samples", "3"])  # fmt: skip
    a, b = sweep.build_configs(args), sweep.build_configs(args)
    assert a == b and len(a) == 3  # drawn here, from --search-seed: the same for every seed
    assert all(1e-5 <= c["lr"] <= 1e-3 and c["n"] in (5, 10) for c in a)
    for bad in (["--random", "lr", "gauss", "0", "1"], ["--random", "lr", "loguniform", "0", "1"],
                ["--grid", "lr"], []):  # fmt: skip
        with pytest.raises(ValueError):
            sweep.build_configs(ap.parse_args(bad))
    assert sweep.main(["--grid", "lr", "1", "2", "--env", "nonsense"]) == 2


def test_train_rejects_ray_options_for_sb3(tmp_path, capsys):
    from agents import train

    assert train.main(["--address", "auto", "-f", str(tmp_path)]) == 2
    assert "--engine rllib" in capsys.readouterr().err
    assert train.main(["--engine", "rllib", "--algo", "sac", "-f", str(tmp_path)]) == 2
    capsys.readouterr()
    # residual agents are SB3 only: a clear error, no run folder config written
    args = ["--engine", "rllib", "-f", str(tmp_path), "--set", "residual.base:LQR"]
    assert train.main(args) == 2
    assert "stable-baselines3 settings" in capsys.readouterr().err
    assert not list(tmp_path.rglob("config.yml"))


# --------------------------------------------------------------- with Ray
@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance with 2 CPUs for this module's tests."""
    import ray  # installed for the tests (requirements/test.txt): a missing Ray fails here
    if not ray.is_initialized():
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    # test-only classes and functions travel to the workers by value
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.shutdown()


def _flaky(marker_dir: str, x: int) -> int:
    """Fails the first time it sees ``x == 2`` (a marker file remembers), then succeeds."""
    marker = Path(marker_dir) / f"seen-{x}"
    if x == 2 and not marker.exists():
        marker.touch()
        raise RuntimeError("injected failure")
    return x * x


def _crash_once(marker_dir: str, x: int) -> int:
    """The worker process dies (no exception) the first time; the retry succeeds."""
    import os

    marker = Path(marker_dir) / "crashed"
    if not marker.exists():
        marker.touch()
        os._exit(1)
    return x + 1


def _always_fails(x: int) -> int:
    if x == 1:
        raise RuntimeError("injected permanent failure")
    return x


@ray_group
def test_ray_map_retries_and_reports(ray_local, tmp_path):
    out = _ray.ray_map(_flaky, [0, 1, 2, 3], shared=str(tmp_path), max_retries=1)
    assert out == [0, 1, 4, 9]  # the failed task was retried, none dropped, order kept
    assert (tmp_path / "seen-2").exists()
    with pytest.raises(_ray.RayTaskFailed, match=r"task 1 \(1\) failed after 2 attempt") as e:
        _ray.ray_map(_always_fails, [0, 1, 2], max_retries=1)
    assert e.value.index == 1 and "injected permanent failure" in str(e.value)
    with pytest.raises(_ray.RayTaskFailed):  # no retries: the first failure is reported
        _ray.ray_map(_flaky, [2], shared=str(tmp_path / "none"), max_retries=0)
    (tmp_path / "c").mkdir()
    assert _ray.ray_map(_crash_once, [5], shared=str(tmp_path / "c"), max_retries=1) == [6]
    assert (tmp_path / "c" / "crashed").exists()  # a dead worker's task was retried too


class FlakyPolicy:
    """Trapezoid baseline whose first episode anywhere fails once (marker file)."""

    def __init__(self, marker: Path, always: bool = False) -> None:
        from agents.baselines import make_baseline

        self.inner = make_baseline("trapezoid")
        self.name = "flaky-trapezoid"
        self.marker = str(marker)
        self.always = always

    def reset(self, context) -> None:
        m = Path(self.marker)
        if self.always or not m.exists():
            m.touch()
            raise RuntimeError("injected episode failure")
        self.inner.reset(context)

    def act(self, obs, info):
        return self.inner.act(obs, info)


@ray_group
def test_evaluate_on_ray_equals_serial(ray_local, tmp_path):
    from agents import evaluate
    from agents.baselines import make_baseline

    kw = {"episodes": 2, "seed": 321, "ranges": ("held_out",)}
    serial, _ = evaluate.evaluate([make_baseline("trapezoid")], TRANSPORT, **kw)
    pols = [make_baseline("trapezoid"), FlakyPolicy(tmp_path / "failed-once")]
    fanned, traces = evaluate.evaluate(pols, TRANSPORT, ray_address="auto", max_retries=2,
                                       keep_traces=True, **kw)  # fmt: skip
    assert (tmp_path / "failed-once").exists()  # one task failed and was retried
    assert fanned[0] == serial[0]
    assert {k: v for k, v in fanned[1].items() if k != "policy"} == {
        k: v for k, v in serial[0].items() if k != "policy"}  # fmt: skip
    assert traces[("trapezoid", "held_out")][0].trace  # the first episode's trace came back
    with pytest.raises(_ray.RayTaskFailed, match="episode"):
        evaluate.evaluate([FlakyPolicy(tmp_path / "always", always=True)], TRANSPORT,
                          ray_address="auto", max_retries=1, **kw)  # fmt: skip
    # the command line: same JSON as the serial command
    out = tmp_path / "ev"
    assert evaluate.main(["--policies", "trapezoid", "--episodes", "2", "--seed", "321",
                          "--ranges", "held_out", "--ray", "local", "--out", str(out)]) == 0
    assert json.loads((out.with_suffix(".json")).read_text()) == serial


@ray_group
@pytest.mark.slow  # a whole diagnosis twice (about a minute); the worker-process route is in
# the default suite (tests/sysid/test_field_robust.py)
def test_identify_on_ray_equals_serial(ray_local, tmp_path, monkeypatch):
    import crane_env.cli as cli
    from crane_env.sysid.diagnosis import identify
    from crane_env.sysid.virtual import hidden_effect_campaign

    camp = tmp_path / "campaign"
    hidden_effect_campaign(camp, 3, ("drive_lag",), ideal=True)
    serial = identify(camp)
    assert [f["effect"] for f in serial.report["findings"]] == ["drive_lag"]
    stages = []
    real_map = _ray.ray_map

    def counting_map(fn, items, **kw):
        stages.append(kw["what"])
        return real_map(fn, items, **kw)

    monkeypatch.setattr(_ray, "ray_map", counting_map)
    out = tmp_path / "report.json"  # the command line, fanned out on the running instance
    assert cli.main(["identify", str(camp), "--ray", "auto", "--json", str(out)]) == 0
    assert {"estimate", "build_terms", "replay", "fit"} <= set(stages)
    fanned = json.loads(out.read_text())
    assert json.dumps(fanned, sort_keys=True) == json.dumps(serial.report, sort_keys=True)


def _tiny_rllib(tmp_path: Path, steps: int, *extra: str) -> list[str]:
    return ["--engine", "rllib", "--env", DAMPING, "-n", str(steps), "-f", str(tmp_path),
            "--eval-freq", "200", "--save-freq", "200", "--eval-episodes", "1",
            "--set", "num_envs_per_env_runner:2", "rollout_fragment_length:100",
            "train_batch_size_per_learner:200", "minibatch_size:100", "num_epochs:1",
            "model.fcnet_hiddens:[16,16]", *extra]  # fmt: skip


@ray_group
def test_rllib_run_folder_evaluate_and_resume(ray_local, tmp_path, capsys):
    from agents import evaluate, train
    from agents.rllib import RLlibPolicy

    argv = _tiny_rllib(tmp_path, 400, "--num-env-runners", "1", "--final-eval-episodes", "1")
    assert train.main(argv) == 0
    run = tmp_path / "ppo_rllib" / "CraneSwayDamping-v0_0"
    for f in ("config.yml", "args.yml", "command.txt", "training.json", "checkpoints/last.json",
              "final_module/module", "final_module/obs_filter.npz", "best_module/module",
              "eval/evaluations.npz", "evaluation.json", "evaluation.md"):  # fmt: skip
        assert (run / f).exists(), f
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["engine"] == "rllib" and cfg["num_env_runners"] == 1
    assert cfg["model"]["fcnet_hiddens"] == [16, 16]
    info = json.loads((run / "training.json").read_text())
    assert info["num_timesteps"] == 400 and info["engine"] == "rllib"
    last = json.loads((run / "checkpoints" / "last.json").read_text())
    assert last["num_timesteps"] == 400 and (run / "checkpoints" / last["folder"]).is_dir()
    # evaluate picks the RLlib adapter from the run folder's config
    pol = evaluate.load_run_policy(run)
    assert isinstance(pol, RLlibPolicy)
    obs = np.linspace(-1.0, 1.0, pol.module.observation_space.shape[0])
    a1, a2 = pol.act(obs, {}), pol.act(obs, {})
    assert a1.shape == (3,) and np.array_equal(a1, a2) and np.all(np.abs(a1) <= 1.0)
    capsys.readouterr()
    assert evaluate.main(["--run", str(run), "--policies", "--env", DAMPING, "--episodes", "1",
                          "--ranges", "held_out", "--json"]) == 0  # fmt: skip
    recs = json.loads(capsys.readouterr().out)
    assert recs[0]["policy"] == "ppo_rllib:CraneSwayDamping-v0_0" and recs[0]["episodes"] == 1
    # the RLlib policy travels to Ray workers too: same records
    fanned, _ = evaluate.evaluate([pol], DAMPING, episodes=1, ranges=("held_out",),
                                  env_kwargs=pol.env_kwargs, ray_address="auto")  # fmt: skip
    assert fanned == recs
    # --resume continues from the last checkpoint (sampling in the driver this time)
    assert train.main(_tiny_rllib(tmp_path, 600, "--resume", "--num-env-runners", "0",
                                  "--no-final-eval")) == 0  # fmt: skip
    info = json.loads((run / "training.json").read_text())
    assert info["num_timesteps"] == 600 and info["iterations"] == 1
    assert len((run / "command.txt").read_text().splitlines()) == 2
    with np.load(run / "eval" / "evaluations.npz") as h:
        assert list(h["timesteps"]) == [200, 400, 600]


@ray_group
def test_sweep_sb3_table(ray_local, tmp_path):
    from agents import sweep

    out = tmp_path / "table"
    rc = sweep.main(["--engine", "sb3", "--env", DAMPING, "-n", "64", "--grid", "learning_rate",
                     "1e-4", "3e-4", "--seeds", "0", "1", "--set", "n_envs:2", "n_steps:32",
                     "batch_size:32", "n_epochs:1", "--eval-episodes", "1", "-f",
                     str(tmp_path / "logs"), "--out", str(out), "--verbose", "0"])  # fmt: skip
    assert rc == 0
    data = json.loads(out.with_suffix(".json").read_text())
    rows, trials = data["configs"], data["trials"]
    assert [r["hp.learning_rate"] for r in rows] == [1e-4, 3e-4]
    assert len(trials) == 4 and all("error" not in t for t in trials)
    for r in rows:
        vals = [t["episode_return"] for t in trials if t["config_id"] == r["config_id"]]
        assert r["finished"] == 2 and r["failed"] == []
        assert r["episode_return_mean"] == pytest.approx(np.mean(vals))
        assert r["episode_return_std"] == pytest.approx(np.std(vals, ddof=1))
        for t in trials:
            if t["config_id"] == r["config_id"]:
                cfg = yaml.safe_load((Path(t["run"]) / "config.yml").read_text())
                assert cfg["learning_rate"] == r["hp.learning_rate"]
    assert "c001" in out.with_suffix(".md").read_text()
    assert out.with_suffix(".csv").read_text().startswith("config_id,hp.learning_rate")


@ray_group
@pytest.mark.slow
def test_sweep_rllib_and_failed_trials_are_listed(ray_local, tmp_path):
    from agents import sweep

    out = tmp_path / "table"
    rc = sweep.main(["--engine", "rllib", "--env", DAMPING, "-n", "200", "--grid",
                     "model.fcnet_activation", "tanh", "no-such-activation", "--seeds", "0",
                     "--set", "num_envs_per_env_runner:2",
                     "rollout_fragment_length:100", "train_batch_size_per_learner:200",
                     "minibatch_size:100", "num_epochs:1", "eval_episodes:1", "--eval-episodes",
                     "1", "-f", str(tmp_path / "logs"), "--out", str(out), "--verbose", "0",
                     "--max-failures", "0"])  # fmt: skip
    data = json.loads(out.with_suffix(".json").read_text())
    ok = [t for t in data["trials"] if "error" not in t]
    bad = [t for t in data["trials"] if "error" in t]
    assert rc == 1 and len(ok) == 1 and len(bad) == 1  # the bad activation: listed, not dropped
    assert data["configs"][1]["failed"] == [0] and data["configs"][1]["finished"] == 0
