"""Diagnosis: hidden effects are found from the campaign files alone."""

from __future__ import annotations

import argparse
import json
import math
import shutil

import numpy as np
import pytest

from crane_env.cli.identify import register as add_identify_parser
from crane_env.model.extensions import (
    REGISTRY,
    ExtendedCraneModel,
    available_extensions,
    build_model,
    get_extension,
    lag_filter,
    model_factory,
    projected_damping_ratios,
)
from crane_env.model.parameters import OperatingPoint
from crane_env.sysid.campaign import CampaignError, read_campaign
from crane_env.sysid.diagnosis import (
    IdentificationError,
    diagnosis_failures,
    identify,
)
from crane_env.sysid.virtual import HIDDEN_RANGES, hidden_effect_campaign, make_campaign


def hidden_campaign(path, seed: int, names: tuple[str, ...]):
    """The acceptance test's campaign (:func:`crane_env.sysid.virtual.hidden_effect_campaign`)."""
    return hidden_effect_campaign(path, seed, names, ideal=True)


def _check_found(report: dict, effects: dict) -> None:
    assert not diagnosis_failures(report, effects), (
        diagnosis_failures(report, effects), report["base"]["candidates"])


# ================================================================= registry
def test_registry_names_and_extended_models(params):
    names = ["structural_damping", "pendulum_damping", "drive_lag", "rope_elasticity",
             "slewing_compliance", "jib_radial_bending"]  # fmt: skip
    assert set(REGISTRY) == set(names)
    assert available_extensions() == names
    op = OperatingPoint(600.0, 150.0, 2.0)
    for name in ("rope_elasticity", "slewing_compliance", "jib_radial_bending"):
        ext = get_extension(name)
        assert ext.affects == "frequencies" and ext.fitted[0].name == ext.main_parameter
        m = ext.build(params, op)
        assert isinstance(m, ExtendedCraneModel) and m.n_m == 13
        free = {"rope_elasticity": 10, "slewing_compliance": 11, "jib_radial_bending": 12}[name]
        assert list(np.flatnonzero(~m.frozen[10:]) + 10) == [free]
        assert model_factory({name: {}})(params, op).n_x == 32
    # the reeving default and the held data-sheet parameters
    rope = get_extension("rope_elasticity")
    assert [p.name for p in rope.fitted] == ["ea_per_fall"]
    assert rope.defaults()["n_falls"] == params.rope_falls
    assert rope.defaults()["ea_per_fall"] * params.rope_falls == pytest.approx(params.rope_ea)
    # jib bending: beta is held by the guying alone (eq. 51 without the lumped bending)
    jib = get_extension("jib_radial_bending").build(params, op)
    assert jib.params.c_jy == pytest.approx(params.diagnostics["c_g"])
    assert jib.params.c_jy > params.c_jy
    with pytest.raises(KeyError, match="unknown extension"):
        get_extension("wind")
    with pytest.raises(ValueError, match="outside its bounds"):
        build_model(params, op, {"structural_damping": {"zeta_s": 1.5}})
    with pytest.raises(ValueError, match="unknown parameter"):
        build_model(params, op, {"drive_lag": {"t": 0.1}})
    assert type(build_model(params, op, None)).__name__ == "CraneModel"


def test_lag_filter_is_exact():
    """Step command: the step means integrate to the continuous lag's speed exactly."""
    tau, dt, u = 0.3, 0.01, 0.5
    a, a_end = lag_filter(np.full((200, 3), u), tau, dt)
    t = dt * np.arange(1, 201)
    v_exact = u * (t - tau * (1.0 - np.exp(-t / tau)))
    assert np.allclose(np.cumsum(a[:, 0]) * dt, v_exact, rtol=0, atol=1e-12)
    assert a_end[0] == pytest.approx(u * (1.0 - math.exp(-2.0 / tau)), rel=1e-12)
    assert np.array_equal(lag_filter(np.ones((5, 3)), 0.0, dt)[0], np.ones((5, 3)))


def test_extended_model_damping_and_lag(params):
    op = OperatingPoint(600.0, 150.0, 2.0)
    m = build_model(params, op, {"structural_damping": {"zeta_s": 0.02},
                                 "pendulum_damping": {"zeta_p": 0.01}})  # fmt: skip
    assert isinstance(m, ExtendedCraneModel)
    from crane_env.modal.analysis import modal_analysis

    res = modal_analysis(m, 25.0, 12.0, check=False)
    z = projected_damping_ratios(res, m.damping_at(25.0, 12.0))
    want = [0.01 if "pendulum" in k else 0.02 for k in res.kinds]
    assert np.allclose(z, want, atol=1e-9)
    # the lag delays the drive: simulate and step agree, and the speed lags the command
    lag = build_model(params, op, {"drive_lag": {"tau": 0.5}})
    x0 = lag.rest_state(0.0, 25.0, 12.0)
    table = np.zeros((20, 3))
    table[:10, 1] = 0.3
    tr = lag.simulate(x0, table, 2.0, 0.1)
    x = x0.copy()
    lag.reset_drive_lag()
    for row in table:
        x, _ = lag.step(x, row, 0.1)
    assert np.allclose(x, tr.x[-1], atol=1e-10)
    v_nolag = 0.3 * 1.0
    assert 0.0 < tr.x[100, 24] < v_nolag * 0.7  # after 1 s the lagged speed is behind
    assert tr.x[-1, 24] == pytest.approx(v_nolag, rel=0.2)


# =============================================================== diagnosis
#: Seeds of the default tests, fixed before looking at the outcome (the first of the seed
#: survey's 1..10 for every case); test_identify_seed_survey (slow) runs all ten.
DEFAULT_SEED = 1
SURVEY_SEEDS = range(1, 11)
TWO = ("structural_damping", "pendulum_damping")


@pytest.mark.parametrize("name", list(HIDDEN_RANGES))
def test_hidden_effect_is_named(tmp_path, name):
    vc, effects = hidden_campaign(tmp_path / "c", DEFAULT_SEED, (name,))
    res = identify(vc.path)  # from the files alone
    _check_found(res.report, effects)


#: Survey failures that are understood (docs/measured-data.md, "Seed surveys"), by (case, seed).
KNOWN_FAILURES = {
    # EA 6.8e5 N at payloads 300 and 1000 kg: the fit is right (6.9e5 N, stiffnesses back at
    # the data sheet's) and the held-out replay error drops fivefold, but at 300 kg the soft
    # rope makes the records nonlinear (noise-free free decay: jib radial mode at 1.338 Hz,
    # linear model 1.297 Hz; 1.298 Hz at 1/100 of the energy), which the extended model's
    # linear frequencies miss: the held-out chi2 rises (140 -> 151) and the rope is not named
    ("rope_elasticity", 3),
    # ei_y_factor 0.334, found as 0.335 with a 36 % held-out gain, but the verdict stays
    # unexplained: the emergency stop at 300 kg leaves its frequency terms 90 in chi2 over six
    # (the true model scores the same, 130 against the limit 118). Same cause as above: the
    # extended model's frequency terms carry the bias correction of the base model's replay,
    # not of its own
    ("jib_radial_bending", 3),
}


@pytest.mark.slow
def test_identify_seed_survey(tmp_path):
    """The acceptance test over seeds 1..10 of every case (benchmarks/identify_seeds.py).

    Every case passes on at least 9 of the 10 seeds, and every failure is a known one
    (:data:`KNOWN_FAILURES`); with no hidden effect, the verdict is ``none`` on all.
    """
    failures = []
    for case in [*((n,) for n in HIDDEN_RANGES), (), TWO]:
        for seed in SURVEY_SEEDS:
            path = tmp_path / f"{'+'.join(case) or 'none'}_{seed}"
            vc, effects = hidden_campaign(path, seed, case)
            why = diagnosis_failures(identify(vc.path).report, effects)
            if why:
                failures.append(("+".join(case) or "none", seed, why))
            shutil.rmtree(path)
    unknown = [f for f in failures if f[:2] not in KNOWN_FAILURES]
    assert not unknown, unknown
    assert not [f for f in failures if f[0] == "none"]
    for case in {f[0] for f in failures}:
        assert sum(f[0] == case for f in failures) <= len(SURVEY_SEEDS) // 10, failures


def test_campaign_cli_hides_an_effect(tmp_path):
    from crane_env.cli.campaign import parse_effects
    from crane_env.cli.campaign import register as add_campaign_parser

    assert parse_effects(["slewing_compliance:c_slew=4e7,d_slew=0", "drive_lag"]) == {
        "slewing_compliance": {"c_slew": 4e7, "d_slew": 0.0}, "drive_lag": {}}  # fmt: skip
    with pytest.raises(ValueError, match="PARAM=VALUE"):
        parse_effects(["rope_elasticity:ea_per_fall"])
    ap = argparse.ArgumentParser()
    add_campaign_parser(ap.add_subparsers(dest="command"))
    cols = {}
    for key, extra in (("base", []), ("soft", ["--effect", "slewing_compliance:c_slew=4e7"])):
        args = ap.parse_args(["campaign", "--out", str(tmp_path / key), "--payload", "600",
                              "--trolley", "30", "--rope", "10", "--excitations", "free_decay",
                              "--duration", "4", "--noise", "0", *extra])  # fmt: skip
        assert args.func(args) == 0
        cols[key] = read_campaign(tmp_path / key).experiments[0].column("tower_gyro_z")
    # same seed, same kick energies: the soft slewing gear shows in the torsion rate
    assert np.max(np.abs(cols["soft"] - cols["base"])) > 0.1 * np.max(np.abs(cols["base"]))


def test_two_hidden_effects_are_both_named(tmp_path):
    vc, effects = hidden_campaign(tmp_path / "c", DEFAULT_SEED, TWO)
    _check_found(identify(vc.path).report, effects)


def test_no_hidden_effect_gives_none_via_cli(tmp_path):
    vc, _ = hidden_campaign(tmp_path / "c", DEFAULT_SEED, ())
    ap = argparse.ArgumentParser()
    add_identify_parser(ap.add_subparsers(dest="command"))
    out = tmp_path / "out"
    args = ap.parse_args(
        [
            "identify",
            str(vc.path),
            "--json",
            str(out / "report.json"),
            "--report",
            str(out / "report.md"),
            "--plots",
            str(out / "plots"),
        ]
    )
    assert args.func(args) == 0

    def no_nan(token):
        raise AssertionError(f"non-finite number {token} in report.json")

    rep = json.loads((out / "report.json").read_text(), parse_constant=no_nan)
    assert set(rep) == {"verdict", "findings", "partial", "base"}
    assert rep["verdict"] == "none" and rep["findings"] == []
    base = rep["base"]
    assert base["held_out"]["chi2"] <= base["held_out"]["chi2_limit"]
    assert set(base["split"]["calibration"]).isdisjoint(base["split"]["held_out"])
    assert {c["effect"] for c in base["candidates"]} == set(available_extensions())
    md = (out / "report.md").read_text()
    for s in ("Verdict: none", "## Base model", "## Candidate causes", "## Findings"):
        assert s in md
    pngs = {p.name for p in (out / "plots").iterdir()}
    assert {"frequency_errors.png", "damping.png", "figure4_trolley.png"} <= pngs
    ids = base["split"]["calibration"] + base["split"]["held_out"]
    assert {f"experiment_{i}.png" for i in ids} <= pngs  # spectra and replays per experiment
    assert not [p for p in (out / "plots").iterdir() if p.name.startswith(".")]  # atomic


# =============================================================== malformed
def test_malformed_campaigns(tmp_path):
    vc = make_campaign(tmp_path / "c", seed=5, grid={"payload": (600.0,), "trolley": (20.0,),
                       "rope": (10.0,)}, excitations=("free_decay",), duration=10.0,
                       ideal=True)  # fmt: skip
    with pytest.raises(IdentificationError, match="at least 2"):
        identify(vc.path)
    with pytest.raises(FileNotFoundError):
        identify(tmp_path / "nothing")
    bad = tmp_path / "bad"
    shutil.copytree(vc.path, bad)
    e = vc.campaign.experiments[0]
    csv = bad / e.file
    lines = csv.read_text().splitlines()
    lines[5] = lines[5].replace(",", ",x", 1)
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(CampaignError, match=rf"experiment '{e.id}', row 6"):
        identify(bad)
