"""The diagnosis on realistic campaigns: a hidden effect on top of stiffness errors and a
real logger's imperfections, and cranes whose physics the library lacks.

The campaigns (:func:`crane_env.sysid.virtual.hidden_effect_campaign`, realistic
default) carry noise and a per-experiment bias on every column, encoders and drive
speeds included, IMU misalignment and the logger's anti-alias filter; every
calibrated stiffness is off the data sheet by up to 20 %; the hidden magnitude and
the plan are drawn from the seed. The seeds were fixed before the first run. The
recovered parameter is compared with the true value
(:func:`crane_env.sysid.diagnosis.diagnosis_failures`: within 20 % and inside its
own interval). ``benchmarks/identify_seeds.py --realistic`` runs the same cases over
more seeds; ``docs/measured-data.md`` says where the diagnosis still fails.
"""

from __future__ import annotations

import pytest

from crane_env.sysid.decoys import DECOY_KINDS, decoy_campaign
from crane_env.sysid.diagnosis import diagnosis_failures, identify
from crane_env.sysid.virtual import HIDDEN_RANGES, hidden_effect_campaign

SEEDS = (11, 12)
#: The one realistic diagnosis of the default suite (about a minute): a damping effect on
#: a crane 20 % off its data sheet, where a base calibration weaker than the extension
#: fits lets a rigid rope gain by its re-calibrated stiffnesses alone. Every other case
#: and seed is ``slow``.
DEFAULT_CASE = ("structural_damping", 11)
#: Experiments per campaign: half a field campaign, except where the evidence lives in
#: a mode few records show (the slewing gear's own mode after emergency stops, which
#: both splits need).
N_EXPERIMENTS = {"slewing_compliance": 24}
DEFAULT_N = 12
CASES = [*HIDDEN_RANGES, "none"]


#: Seeds the diagnosis fails today, each with its cause (docs/measured-data.md,
#: "Realistic campaigns"); strict: a fix shows as an unexpected pass.
KNOWN_FAILURES = {
    ("drive_lag", 12): "tau within 1 %, but the held-out chi2 gains 4 (threshold 10.8)",
    ("rope_elasticity", 12): "EA within 6 %, verdict unexplained (emergency-stop replays)",
    ("slewing_compliance", 11): "c_slew within 1 %, held-out gain 0.3 % (gear absorbed "
                                "into c_tz)",
    ("jib_radial_bending", 12): "ei_y within 0.1 %, verdict unexplained: c_tz calibrated "
                                "5 % low leaves the emergency-stop replays off",
    ("jib_mass_distribution", 11): "absorbed into c_tz and i_zz_j: verdict none",
}  # fmt: skip


def _names(case: str) -> tuple[str, ...]:
    return () if case == "none" else (case,)


def _marks(case: str, seed: int) -> list:
    marks = [] if (case, seed) == DEFAULT_CASE else [pytest.mark.slow]
    if (case, seed) in KNOWN_FAILURES:
        marks.append(pytest.mark.xfail(reason=KNOWN_FAILURES[case, seed], strict=True))
    return marks


@pytest.mark.parametrize(("case", "seed"), [
    pytest.param(c, s, marks=_marks(c, s)) for c in CASES for s in SEEDS])  # fmt: skip
def test_hidden_effect_on_a_realistic_campaign(tmp_path, case, seed):
    n = N_EXPERIMENTS.get(case, DEFAULT_N)
    vc, effects = hidden_effect_campaign(tmp_path / "c", seed, _names(case), n_experiments=n)
    rep = identify(vc.path).report  # from the files alone
    assert not diagnosis_failures(rep, effects), (
        diagnosis_failures(rep, effects), vc.stiffness_factors,
        [(c["effect"], c.get("delta_bic"), c.get("held_out")) for c in rep["base"]["candidates"]])


@pytest.mark.parametrize(("kind", "seed"), [
    pytest.param(k, s, marks=_marks(k, s)) for k in DECOY_KINDS for s in SEEDS])  # fmt: skip
def test_physics_outside_the_library_is_unexplained(tmp_path, kind, seed):
    vc, truth = decoy_campaign(tmp_path / "c", seed, kind, n_experiments=DEFAULT_N)
    rep = identify(vc.path).report
    assert rep["verdict"] == "unexplained", (truth, rep["verdict"])
    assert rep["findings"] == [], (truth, rep["findings"])  # no library effect named
