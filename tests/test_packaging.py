"""Packaging: metadata, dependency floors and pins, what the package ships, sympy-free run time."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]


def _pins(path: Path) -> dict[str, str]:
    """``name -> version`` of the ``name==version`` lines of a requirements file."""
    out = {}
    for line in path.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==([^\s;#]+)", line.strip())
        if m:
            out[m.group(1).lower().replace("_", "-")] = m.group(2)
    return out


def _requirements(extra: str | None = None) -> dict[str, str]:
    """``name -> specifier`` of the dependencies (or of one extra) in pyproject.toml."""
    reqs = PROJECT["dependencies"] if extra is None else PROJECT["optional-dependencies"][extra]
    out = {}
    for r in reqs:
        m = re.match(r"^([A-Za-z0-9_.-]+)(?:\[[^\]]*\])?\s*(.*)$", r)
        out[m.group(1).lower()] = m.group(2)
    return out


def _release(version: str) -> tuple[int, ...]:
    """``"1.1.0"`` -> ``(1, 1)``: release numbers without trailing zeros."""
    parts = [int(p) for p in version.split(".")]
    while parts and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def test_license_is_mit_and_shipped():
    assert PROJECT["license"] == "MIT"
    for pattern in PROJECT["license-files"]:
        assert list(ROOT.glob(pattern)), f"license file {pattern} missing"
    assert "MIT" in (ROOT / "LICENSE").read_text()


def test_torch_pinned_everywhere():
    """Every mention of torch pins 2.13.0 (another version pulls a multi-GB CUDA build)."""
    for extra, reqs in PROJECT["optional-dependencies"].items():
        for r in reqs:
            if re.match(r"^torch\b", r):
                assert r == "torch==2.13.0", (extra, r)
    for path in sorted((ROOT / "requirements").glob("*.txt")):
        pins = _pins(path)
        assert pins.get("torch", "2.13.0") == "2.13.0", path.name
        assert not re.search(r"^torch\s*[<>~!]", path.read_text(), re.M), path.name


def test_floors_match_pyproject():
    """requirements/floors.txt pins exactly the floors that pyproject.toml claims."""
    floors = _pins(ROOT / "requirements" / "floors.txt")
    gym = _requirements()["gymnasium"]
    assert gym.startswith(">=") and _release(gym[2:]) == _release(floors["gymnasium"])
    for extra in ("train", "test"):
        sb3 = _requirements(extra)["stable-baselines3"]
        assert sb3.startswith(">=") and _release(sb3[2:]) == _release(floors["stable-baselines3"])
    assert floors["torch"] == "2.13.0"


def test_floor_features_present():
    """The installed gymnasium has the features the floors stand for."""
    from gymnasium.vector import AutoresetMode

    assert {m.name for m in AutoresetMode} >= {"NEXT_STEP", "SAME_STEP"}


def test_sympy_only_in_the_derive_extra():
    assert "sympy" not in _requirements()
    assert "sympy" in _requirements("derive")
    assert "sympy" in _requirements("test")
    assert "threadpoolctl" in _requirements()


def test_benchmarks_are_not_installed():
    """The wheel holds crane_env and agents only; benchmarks/ stays in the checkout."""
    from setuptools import find_packages

    find = PYPROJECT["tool"]["setuptools"]["packages"]["find"]
    assert find["include"] == ["crane_env*", "agents*"]
    packages = find_packages(str(ROOT), include=find["include"])
    assert "crane_env" in packages and "agents" in packages
    assert not [p for p in packages if p.startswith(("benchmarks", "tests"))]
    assert (ROOT / "benchmarks" / "__init__.py").is_file()


def test_make_targets():
    """`make test` stays lint + the parallel suite; bench and test-floors exist."""
    text = (ROOT / "Makefile").read_text()
    test = re.search(r"^test: .*\n((?:\t.*\n)+)", text, re.M).group(1)
    assert test.split("\n")[:2] == ["\t$(VENV)/bin/ruff check .", "\t$(PY) -m pytest -n 2 -q"]
    assert re.search(r"^run: .*\n\t\$\(PY\) train\.py$", text, re.M)
    assert re.search(r"^bench: .*\n\t\$\(VENV\)/bin/crane-env bench --json$", text, re.M)
    assert re.search(r"^test-floors: ", text, re.M)
    assert "requirements/floors.txt" in text


NO_SYMPY = textwrap.dedent(
    """
    import sys

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("sympy", "mpmath"):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked by the test)")
            return None

    sys.meta_path.insert(0, Block())
    for name in [m for m in sys.modules if m.split(".")[0] in ("sympy", "mpmath")]:
        del sys.modules[name]

    import gymnasium
    import numpy as np

    import crane_env
    from crane_env.model.simulation import CraneModel

    env = gymnasium.make("crane_env/CraneTransport-v0")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    venv = gymnasium.make_vec(
        "crane_env/CraneTransport-v0", num_envs=2, vectorization_mode="vector_entry_point"
    )
    venv.reset(seed=0)
    model = CraneModel()
    x, _ = model.step(model.rest_state(), [0.01, 0.1, 0.0], 0.5)
    assert np.all(np.isfinite(x))
    import crane_env.cli, crane_env.modal.analysis, crane_env.sysid.diagnosis  # noqa: E401
    print("ok")
    """
)


def test_runs_without_sympy():
    """The envs, the simulation, modal analysis, diagnosis and the CLI import no sympy."""
    out = subprocess.run(
        [sys.executable, "-c", NO_SYMPY], capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "ok"


@pytest.mark.parametrize("given, expected", [
    ({}, "PASSIVE 100000"),
    ({"OMP_WAIT_POLICY": "ACTIVE"}, "ACTIVE -"),
    ({"GOMP_SPINCOUNT": "5"}, "- 5"),
])  # fmt: skip
def test_openmp_waits_passively_unless_the_user_chose(given, expected):
    """``import crane_env`` sets a passive OpenMP wait after a short spin for the process
    (numba's and torch's OpenMP threads must not spin against each other) and keeps a
    user's own choice of either setting."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(given)
    code = ("import os, crane_env; e = os.environ; "
            "print(e.get('OMP_WAIT_POLICY', '-'), e.get('GOMP_SPINCOUNT', '-'))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)  # fmt: skip
    assert out.stdout.strip() == expected
