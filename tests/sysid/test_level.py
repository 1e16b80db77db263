"""The level check: an IMU mounted tilted is found from its static reading.

Realistic campaigns (noise and a per-record bias on every column, IMU
misalignment of a few tenths of a degree, the anti-alias filter, stiffnesses off
the data sheet) of four short records; the tilt is drawn within the decoy's range
and its axis from the seed. The check compares each IMU's mean horizontal
specific force with the replay's: a level IMU stays within the sensor-offset and
mounting floor, one tilted by degrees is ``g sin(tilt)`` off.
"""

from __future__ import annotations

import math

import pytest

from crane_env.sysid.decoys import TILT_RANGE, decoy_campaign
from crane_env.sysid.diagnosis import Diagnosis
from crane_env.sysid.level import G, level_check, level_notes
from crane_env.sysid.terms import LEVEL_FLOOR
from crane_env.sysid.virtual import hidden_effect_campaign

KW = {"n_experiments": 4, "duration": 20.0}


def _check(vc) -> dict:
    dg = Diagnosis(vc.campaign)
    dg.quiet = True
    for ed in dg.exps.values():  # replayable as the diagnosis' estimates step decides
        ed.replayable = ed.exp.excitation != "free_decay"
    return level_check(dg, {})


@pytest.mark.parametrize("imu", ["jib_imu", "tower_imu"])
def test_a_tilted_imu_fails_the_level_check(tmp_path, imu):
    vc, truth = decoy_campaign(tmp_path / "c", 5, "tilted_imu", imu=imu, **KW)
    check = _check(vc)
    assert not check[imu]["passed"], check
    other = "tower_imu" if imu == "jib_imu" else "jib_imu"
    assert check[other]["passed"], check
    # the offset is gravity's projection of the tilt (to the floor: offsets, misalignment)
    off = math.hypot(*check[imu]["mean_offset"])
    assert abs(off - G * math.sin(truth["tilt"])) < LEVEL_FLOOR, (off, truth["tilt"])
    assert TILT_RANGE[0] <= truth["tilt"] <= TILT_RANGE[1]
    notes = level_notes(check)
    assert len(notes) == 1 and notes[0].startswith(imu)


def test_level_imus_pass(tmp_path):
    vc, _ = hidden_effect_campaign(tmp_path / "c", 5, (), **KW)
    check = _check(vc)
    assert set(check) == {"jib_imu", "tower_imu"}
    assert all(c["passed"] for c in check.values()), check
    assert level_notes(check) == []
