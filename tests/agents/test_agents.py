"""Training (train.py), resume after interruption, and evaluation determinism."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _train(args: list[str], **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        **kw,
    )


SMALL = [
    "--n-envs",
    "2",
    "--no-progress",
    "--no-final-eval",
    "--eval-freq",
    "512",
    "--eval-episodes",
    "1",
    "--save-freq",
    "512",
]


def test_training_smoke_run_folder(tmp_path):
    """A few hundred steps in a subprocess: the run folder holds what the README promises."""
    out = _train(["-n", "1024", "-f", str(tmp_path), "--env-kwargs", "control_period:0.2", *SMALL])
    assert out.returncode == 0, out.stderr
    run = tmp_path / "ppo" / "CraneTransport-v0_0"
    for name in (
        "config.yml",
        "args.yml",
        "command.txt",
        "final_model.zip",
        "vecnormalize.pkl",
        "training.json",
        "checkpoints/last.json",
        "best_model.zip",
    ):
        assert (run / name).exists(), name
    assert list((run / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    assert "control_period: 0.2" in (run / "config.yml").read_text()
    assert "train.py" in (run / "command.txt").read_text()
    assert json.loads((run / "training.json").read_text())["num_timesteps"] >= 1024
    ptr = json.loads((run / "checkpoints" / "last.json").read_text())
    assert (run / "checkpoints" / ptr["folder"] / "model.zip").exists()
    assert (run / "checkpoints" / ptr["folder"] / "vecnormalize.pkl").exists()
    assert (run / "best_vecnormalize.pkl").exists()
    # the default transport agent is a residual on the LQR; evaluation composes the same loop
    assert "residual:" in (run / "config.yml").read_text()
    from agents.evaluate import SB3Policy, evaluate

    pol = SB3Policy(run)
    assert pol.residual is not None and pol.name.startswith("ppo+LQR")
    kw = {**pol.env_kwargs, "max_episode_steps": 50}
    recs, _ = evaluate([pol], "crane_env/CraneTransport-v0", 1, 3, ("train",), env_kwargs=kw)
    assert recs[0]["episodes"] == 1 and recs[0]["policy"] == pol.name
    again = _train(["-n", "512", "-f", str(tmp_path), *SMALL])
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "ppo" / "CraneTransport-v0_0-2" / "final_model.zip").exists()  # new folder
    missing = _train(["-n", "512", "-f", str(tmp_path / "none"), "--resume", *SMALL])
    assert missing.returncode == 2 and "--resume" in missing.stderr


def test_resume_after_interruption(tmp_path):
    """Kill a run after its first checkpoint; --resume continues from it to the full count."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    args = [sys.executable, str(ROOT / "train.py"), "-n", "200000", "-f", str(tmp_path), *SMALL]
    proc = subprocess.Popen(
        args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    last = tmp_path / "ppo" / "CraneTransport-v0_0" / "checkpoints" / "last.json"
    t0 = time.time()
    while not last.exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.time() - t0 < 240, "no checkpoint written"
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = json.loads(last.read_text())["num_timesteps"]
    assert 0 < done < 200000
    out = _train(["-n", str(done + 1024), "-f", str(tmp_path), "--resume", *SMALL])
    assert out.returncode == 0, out.stderr
    assert "resuming" in out.stdout and f"at {done} " in out.stdout
    info = json.loads((last.parent.parent / "training.json").read_text())
    assert info["num_timesteps"] >= done + 1024


def test_evaluations_see_the_same_episodes(tmp_path):
    """Every EvalCallback evaluation runs the same held-out episodes: a policy that does not
    change (learning rate 0, no normalisation) scores the same each time, while its episodes
    differ from one another (the stock callback would draw new ones every time)."""
    import numpy as np

    args = ["-n", "1536", "-f", str(tmp_path), "--env-kwargs", "max_episode_steps:30",
            "--set", "learning_rate:0.0", "normalize:false", "n_steps:256", "--n-envs", "2",
            "--no-progress",
            "--no-final-eval", "--eval-freq", "512", "--eval-episodes", "2"]  # fmt: skip
    out = _train(args)
    assert out.returncode == 0, out.stderr
    h = np.load(tmp_path / "ppo" / "CraneTransport-v0_0" / "eval" / "evaluations.npz")
    res = h["results"]
    assert res.shape == (3, 2)
    assert res[0, 0] != res[0, 1]  # two different cranes
    np.testing.assert_array_equal(res[1:], np.broadcast_to(res[0], res[1:].shape))
    # the final sway of the same episodes: the same at every evaluation, one per episode
    run = tmp_path / "ppo" / "CraneTransport-v0_0"
    sw = np.load(run / "eval" / "sway.npz")
    np.testing.assert_array_equal(sw["timesteps"], h["timesteps"])
    assert sw["sway"].shape == (3, 2) and np.all(sw["sway"] > 0)
    np.testing.assert_array_equal(sw["sway"][1:], np.broadcast_to(sw["sway"][0], (2, 2)))
    from agents.curves import main as curves_main
    from agents.curves import read_curve

    c = read_curve(run)
    np.testing.assert_array_equal(c.sway, sw["sway"].mean(axis=1))
    assert np.all(c.success == 0.0)  # 30 steps: no crane arrives
    out = tmp_path / "curves"
    assert curves_main(["--group", "PPO", str(run), "--out", str(out)]) == 0
    assert out.with_suffix(".png").stat().st_size > 0
    assert "| PPO | CraneTransport-v0_0 |" in out.with_suffix(".md").read_text()
    (run / "eval" / "sway.npz").unlink()
    assert curves_main(["--group", "PPO", str(run), "--out", str(out)]) == 2


def test_hyperparams_have_default_block():
    from agents.runs import load_hyperparams

    for algo in ("ppo", "sac", "td3"):
        hp = load_hyperparams(algo, "crane_env/CraneTransport-v0")
        assert hp["n_timesteps"] > 0 and "policy" in hp


@pytest.mark.parametrize("module", ["agents.train", "agents.evaluate", "agents.sweep"])
def test_command_lines_have_help(module):
    """``python -m agents.<x> --help`` prints the options; ``main(argv)`` is the entry point."""
    import importlib

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout and "--env" in out.stdout and "examples:" in out.stdout
    assert callable(importlib.import_module(module).main)


def test_checkpoint_sets_and_run_records(tmp_path):
    """agents.runs: a checkpoint set replaces the older one behind the last.json pointer;
    a failed one leaves the previous set in place; the run records its command and config."""
    import argparse

    from agents.runs import checkpoint_pointer, checkpoint_set, record_run, run_config

    ckpt = tmp_path / "checkpoints"
    assert checkpoint_pointer(ckpt) is None
    for n in (10, 20):
        with checkpoint_set(ckpt, n) as tmp:
            (tmp / "model.zip").write_text(str(n))
    assert checkpoint_pointer(ckpt) == (ckpt / "ckpt-20", 20)
    assert sorted(p.name for p in ckpt.iterdir()) == ["ckpt-20", "last.json"]
    with pytest.raises(RuntimeError), checkpoint_set(ckpt, 30) as tmp:
        (tmp / "model.zip").write_text("30")
        raise RuntimeError("crash while saving")
    assert checkpoint_pointer(ckpt) == (ckpt / "ckpt-20", 20)
    assert sorted(p.name for p in ckpt.iterdir()) == ["ckpt-20", "last.json"]
    args = argparse.Namespace(resume=False, hyperparams=None, seed=0)
    record_run(tmp_path, args, ["--seed", "0"], {"n_timesteps": 5, "env_kwargs": {}})
    args.resume = True
    record_run(tmp_path, args, ["--resume"], {"n_timesteps": 6, "env_kwargs": {}})
    assert (tmp_path / "command.txt").read_text().splitlines() == [
        "python train.py --seed 0", "python train.py --resume"]  # fmt: skip
    assert run_config(tmp_path) == {"n_timesteps": 6, "env_kwargs": {}}
    assert "resume: false" in (tmp_path / "args.yml").read_text()


def test_env_kwargs_parsing():
    from agents.runs import parse_env_kwargs

    assert parse_env_kwargs(
        ["control_period:0.2", "full_state:true", "randomization:held_out"]
    ) == {
        "control_period": 0.2,
        "full_state": True,
        "randomization": "held_out",
    }
    with pytest.raises(ValueError, match="key:value"):
        parse_env_kwargs(["oops"])


def test_evaluation_is_deterministic():
    """Same seeds, same numbers; records follow the documented JSON schema."""
    from agents import evaluate
    from agents.baselines import make_baseline

    pols = [make_baseline("trapezoid"), make_baseline("ZV-modal")]
    kw = {"episodes": 1, "seed": 7, "ranges": ("train",), "env_kwargs": {"max_episode_steps": 300}}
    a, _ = evaluate.evaluate(pols, "crane_env/CraneTransport-v0", **kw)
    b, _ = evaluate.evaluate(pols, "crane_env/CraneTransport-v0", **kw)
    assert a == b
    keys = {
        "policy",
        "range",
        "transport_time_s",
        "residual_sway_m",
        "residual_sway_m_worst",
        "peak_sway_m",
        "jib_tip_rms_m",
        "success_rate",
    }
    for rec in a:
        assert keys <= set(rec)
    # shaping on the pendulum frequency leaves far less residual sway than the bare trapezoid
    assert a[1]["residual_sway_m"] < 0.5 * a[0]["residual_sway_m"]


def test_evaluate_cli_json(capsys):
    from agents import evaluate

    rc = evaluate.main(
        ["--policies", "trapezoid", "--episodes", "1", "--ranges", "held_out", "--json"]
    )
    assert rc == 0
    recs = json.loads(capsys.readouterr().out)
    assert recs[0]["policy"] == "trapezoid" and recs[0]["range"] == "held_out"
    assert evaluate.main(["--policies", "nonsense", "--episodes", "1"]) == 2


def test_paired_comparison_known_answer():
    """Differences policy - reference over the same episodes: mean, standard error, wins."""
    from agents.evaluate import EpisodeResult, comparison_table, paired_comparison

    def res(sway, time):
        pairs = enumerate(zip(sway, time, strict=True))
        return [EpisodeResult(i, True, t, s, 0.0, 0.0, 0.0, 1) for i, (s, t) in pairs]

    traces = {
        ("LQR", "train"): res([0.03, 0.04, 0.05], [40.0, 50.0, 60.0]),
        ("agent", "train"): res([0.02, 0.05, 0.03], [41.0, 49.0, 57.0]),
    }
    (row,) = paired_comparison(traces, "LQR")
    assert row["policy"] == "agent" and row["episodes"] == 3
    assert row["d_residual_sway_m"] == pytest.approx((-0.01 + 0.01 - 0.02) / 3)
    assert row["d_residual_sway_m_se"] == pytest.approx(0.01527525 / 3**0.5, rel=1e-6)
    assert row["d_residual_sway_m_worst"] == pytest.approx(0.01)
    assert row["less_sway_episodes"] == 2
    assert row["d_transport_time_s"] == pytest.approx(-1.0)
    assert row["d_transport_time_s_worst"] == pytest.approx(1.0)
    assert "| agent | train | -6.7 +- 8.8 |" in comparison_table([row])
    with pytest.raises(ValueError, match="not among"):
        paired_comparison(traces, "PID")


def test_evaluate_cli_compare(tmp_path, capsys):
    from agents import evaluate

    out = str(tmp_path / "ev")
    args = ["--policies", "trapezoid", "LQR", "--episodes", "1", "--ranges", "train"]
    assert evaluate.main([*args, "--compare", "LQR", "--out", out]) == 0
    assert "Paired against LQR" in capsys.readouterr().out
    (row,) = json.loads((tmp_path / "ev.compare.json").read_text())
    assert row["policy"] == "trapezoid" and row["reference"] == "LQR"
    assert row["d_residual_sway_m"] > 0  # the bare trapezoid leaves more sway
    assert evaluate.main([*args, "--compare", "PID"]) == 2
    assert evaluate.main([*args, "--compare", "LQR", "--json"]) == 2  # needs --out
    dup = ["--policies", "LQR", "LQR", "--episodes", "1", "--ranges", "train"]
    assert evaluate.main(dup) == 2  # duplicate names
    assert "share the name" in capsys.readouterr().err


@pytest.mark.parametrize("env_id", ["CraneTransport-v0", "CraneSwayDamping-v0"])
def test_pretrained_policy_ships_with_its_record(env_id):
    """Each registered task's shipped policy loads (the model its folder has: both are
    EvalCallback bests) and carries its training record: the command line, seed,
    steps and wall time."""
    from agents.evaluate import PRETRAINED, SB3Policy

    folder = PRETRAINED / env_id
    pol = SB3Policy(folder)
    assert pol.model_file.parent == folder and pol.model_file.exists()
    assert pol.residual is not None  # both are residual agents on the LQR
    cmd = (folder / "command.txt").read_text()
    assert "train.py" in cmd and env_id in cmd
    rec = json.loads((folder / "training.json").read_text())
    assert rec["env"] == f"crane_env/{env_id}"
    assert rec["num_timesteps"] > 0 and rec["wall_time_s"] > 0 and f"--seed {rec['seed']}" in cmd


@pytest.mark.parametrize("env", ["crane_env/CraneTransport-v0", "crane_env/CraneSwayDamping-v0"])
def test_main_job_tables_include_the_field_range_for_transport(monkeypatch, tmp_path, env):
    """After training, train.py prints the evaluation table and, for the transport task, the
    run against the LQR on the field range."""
    from agents import evaluate
    from agents import train as train_mod

    calls = []
    monkeypatch.setattr(train_mod, "train", lambda args, argv: tmp_path)
    monkeypatch.setattr(evaluate, "main", lambda argv: calls.append(argv) or 0)
    assert train_mod.main(["--env", env, "-f", str(tmp_path)]) == 0
    assert calls[0][:2] == ["--run", str(tmp_path)] and "--ranges" not in calls[0]
    if "Transport" in env:
        assert len(calls) == 2
        field = calls[1]
        assert field[field.index("--ranges") + 1] == "field"
        assert field[field.index("--policies") + 1] == "LQR"
        assert field[field.index("--out") + 1] == str(tmp_path / "evaluation_field")
    else:
        assert len(calls) == 1
