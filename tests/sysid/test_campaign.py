"""Campaign reader/writer (format: docs/measurements.md) and the virtual instrumented crane."""

from __future__ import annotations

import argparse
import re
import shutil

import numpy as np
import pytest

from crane_env.cli.campaign import register as add_campaign_parser
from crane_env.sysid.campaign import (
    REQUIRED_COLUMNS,
    CampaignError,
    read_campaign,
    write_campaign,
)
from crane_env.sysid.virtual import (
    damping_ratios,
    make_campaign,
    operating_grid,
)

GRID = {"payload": (600.0,), "trolley": (30.0,), "rope": (15.0,)}


@pytest.fixture(scope="module")
def vc(tmp_path_factory):
    """Small noisy campaign: three excitations, one gap per record."""
    out = tmp_path_factory.mktemp("camp") / "c"
    return make_campaign(out, seed=3, grid=GRID, duration=6.0, gaps=1,
                         excitations=("lift_off", "emergency_stop", "maneuver"))  # fmt: skip


def test_round_trip_and_layout(vc, tmp_path):
    c = vc.campaign
    assert (vc.path / "campaign.toml").is_file() and (vc.path / "reference.toml").is_file()
    assert [e.excitation for e in c.experiments] == ["lift_off", "emergency_stop", "maneuver"]
    out = write_campaign(tmp_path / "copy", c)
    c2 = read_campaign(out)
    assert c2.crane == c.crane and c2.sensors == c.sensors and c2.sample_rate == c.sample_rate
    for a, b in zip(c.experiments, c2.experiments, strict=True):
        assert a.metadata() == b.metadata() and a.columns == b.columns and a.gaps == b.gaps
        for col in a.columns:
            np.testing.assert_array_equal(a.data[col], b.data[col])  # exact (repr floats)
    with pytest.raises(FileExistsError):
        write_campaign(tmp_path / "copy", c)
    write_campaign(tmp_path / "copy", c, overwrite=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left


def test_deterministic_from_seed(tmp_path):
    kw = dict(grid=GRID, duration=2.0, excitations=("free_decay",))
    a = make_campaign(tmp_path / "a", seed=5, **kw)
    b = make_campaign(tmp_path / "b", seed=5, **kw)
    c = make_campaign(tmp_path / "c", seed=6, **kw)
    name = a.campaign.experiments[0].file
    assert (a.path / name).read_bytes() == (b.path / name).read_bytes()
    assert (a.path / name).read_bytes() != (c.path / name).read_bytes()


def test_gaps_reported_nothing_dropped(vc):
    for e in vc.campaign.experiments:
        n_lines = len((vc.path / e.file).read_text().splitlines()) - 1
        assert len(e) == n_lines  # every row read
        assert len(e.gaps) == 1
        a, b = e.gaps[0]
        assert b - a > 1.5 * e.nominal_dt
        segs = e.segments(min_samples=1)
        assert sum(s.stop - s.start for s in segs) == len(e) and len(segs) == 2
        t, data, mask = e.resample()
        assert np.allclose(np.diff(t), e.nominal_dt)
        inside = (t > a + 1e-9) & (t < b - 1e-9)
        assert inside.any() and not mask[inside].any() and mask[~inside].all()
        assert set(data) == set(e.columns) - {"t"}


def test_virtual_physics(tmp_path):
    vc = make_campaign(tmp_path / "clean", seed=0, grid=GRID, duration=4.0, noise=0, bias=0,
                       excitations=("lift_off", "emergency_stop", "maneuver"),
                       ideal=True)  # fmt: skip
    lift, stop, man = vc.campaign.experiments
    p = vc.params
    g = p.g
    # specific force: the jib IMU at rest reads about +g along its (nearly vertical) z axis
    assert abs(man.column("jib_acc_z")[0] - g) < 0.02 * g  # at rest, drives starting
    # at lift-off the structure starts to sink under the new load: less than g
    assert lift.column("jib_acc_z")[0] < man.column("jib_acc_z")[0] - 0.1
    # lift-off excites the radial direction, not the slewing one
    assert np.ptp(lift.column("tower_gyro_y")) > 100 * np.ptp(lift.column("tower_gyro_z")) + 1e-12
    # emergency stop: steady slewing at the drive's speed, braked at the emergency deceleration
    gd = stop.column("gamma_dot")
    assert stop.slewing_speed == pytest.approx(p.slewing.max_speed)
    assert gd[0] == pytest.approx(p.slewing.max_speed) and abs(gd[-1]) < 1e-12
    decel = p.slewing.emergency_deceleration
    assert stop.column("gamma_ddot_cmd")[0] == pytest.approx(-decel, rel=0.2)
    assert np.ptp(stop.column("tower_gyro_z")) > np.ptp(stop.column("tower_gyro_y"))
    # steady slewing before the stop: the relative equilibrium has no start-up sway
    assert abs(stop.column("sway_x")[0] - stop.column("sway_x")[1]) < 1e-4
    # manoeuvre: commanded accelerations logged, drives follow them
    assert man.has("x_tr_ddot_cmd") and np.ptp(man.column("x_tr")) > 0
    assert not lift.has("gamma_ddot_cmd")
    for e in vc.campaign.experiments:
        assert all(e.has(c) for c in REQUIRED_COLUMNS) and e.has("sway_y")


def test_grid_respects_load_chart_and_sensor_checks(params, tmp_path):
    pts = operating_grid(params, {"payload": (600.0, 1500.0), "trolley": (20.0, 38.5),
                                  "rope": (10.0,)})  # fmt: skip
    assert all(pt["payload_mass"] <= params.max_payload(pt["trolley_position"]) for pt in pts)
    assert len(pts) == 3  # 1500 kg at 38.5 m exceeds the 1200 kg of the chart
    with pytest.raises(ValueError, match="elastic upper tower"):
        make_campaign(tmp_path / "x", grid=GRID, tower_imu=2.0, duration=1.0)
    with pytest.raises(ValueError, match="outside the jib"):
        make_campaign(tmp_path / "x", grid=GRID, jib_imu=55.0, duration=1.0)


def test_damping_spec():
    kinds = ("pendulum", "double_pendulum", "tower_bending", "jib_radial")
    z = damping_ratios(kinds, {"structural": 0.02, "pendulum": 0.005, "jib_radial": 0.03})
    np.testing.assert_allclose(z, [0.005, 0.005, 0.02, 0.03])
    np.testing.assert_allclose(damping_ratios(kinds, 0.01), 0.01)
    with pytest.raises(ValueError, match="unknown damping"):
        damping_ratios(kinds, {"bogus": 0.1})


def test_cli_handler(tmp_path, capsys):
    ap = argparse.ArgumentParser()
    add_campaign_parser(ap.add_subparsers())
    args = ap.parse_args(
        [
            "campaign",
            "--out",
            str(tmp_path / "cli"),
            "--payload",
            "600",
            "--trolley",
            "30",
            "--rope",
            "15",
            "--duration",
            "1",
            "--excitations",
            "free_decay",
            "--damping",
            "structural=0.02",
        ]
    )
    assert args.func(args) == 0
    assert len(read_campaign(tmp_path / "cli").experiments) == 1


# ------------------------------------------------------------ malformed files
def _copy(vc, tmp_path):
    dst = tmp_path / "bad"
    shutil.copytree(vc.path, dst)
    return dst


def _edit_toml(d, old, new, count=1):
    p = d / "campaign.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, count))


def _edit_csv(d, file, line, fn):
    p = d / file
    lines = p.read_text().splitlines()
    lines[line - 1] = fn(lines[line - 1])
    p.write_text("\n".join(lines) + "\n")


def _set_cell(col_index, value):
    def fn(line):
        cells = line.split(",")
        cells[col_index] = value
        return ",".join(cells)

    return fn


TOML_CASES = [
    ("hook_mass = 150.0\n", "", r"missing key.*hook_mass"),
    ("hook_mass = 150.0\n", "hook_mass = 150.0\ncolour = 1.0\n", r"unknown key.*colour"),
    ("payload_mass = 600.0", 'payload_mass = "600"', r"payload_mass.*must be a number"),
    ('excitation = "lift_off"', 'excitation = "jump"', r"unknown excitation 'jump'"),
    ("position = 27.0", "position = 3.0", r"elastic upper tower"),
]


@pytest.mark.parametrize(("old", "new", "pattern"), TOML_CASES)
def test_malformed_toml(vc, tmp_path, old, new, pattern):
    d = _copy(vc, tmp_path)
    _edit_toml(d, old, new)
    with pytest.raises(CampaignError, match=pattern) as ei:
        read_campaign(d)
    assert "campaign.toml" in str(ei.value)
    if "sensors" not in old and "position" not in old:
        assert "lift_off_600kg_x30_l15" in str(ei.value)


def test_duplicate_id(vc, tmp_path):
    d = _copy(vc, tmp_path)
    _edit_toml(d, 'id = "emergency_stop_600kg_x30_l15"', 'id = "lift_off_600kg_x30_l15"')
    with pytest.raises(CampaignError, match="duplicate experiment id"):
        read_campaign(d)


def test_malformed_csv(vc, tmp_path):
    e = vc.campaign.experiments[0]
    header = (vc.path / e.file).read_text().splitlines()[0].split(",")
    j = header.index("jib_gyro_y")
    cases = [
        (5, _set_cell(j, "abc"), r"row 5, column 'jib_gyro_y': not a number"),
        (6, _set_cell(j, ""), r"row 6, column 'jib_gyro_y': empty cell"),
        (7, _set_cell(j, "nan"), r"row 7, column 'jib_gyro_y': value must be finite"),
        (8, _set_cell(0, "0.0"), r"row 8, column 't': time must increase"),
        (4, lambda s: s + ",1.0", r"row 4: \d+ fields, the header has \d+"),
        (1, lambda s: s.replace("jib_gyro_x,", ""), r"row 1: missing required column"),
        (1, lambda s: s.replace("jib_gyro_x", "jib_gyro_q"), r"row 1: missing required"),
    ]
    for line, fn, pattern in cases:
        d = _copy(vc, tmp_path)
        _edit_csv(d, e.file, line, fn)
        with pytest.raises(CampaignError, match=pattern) as ei:
            read_campaign(d)
        msg = str(ei.value)
        assert e.file in msg and repr(e.id) in msg, msg
        shutil.rmtree(d)


def test_unknown_column_and_missing_file(vc, tmp_path):
    e = vc.campaign.experiments[1]
    d = _copy(vc, tmp_path)
    _edit_csv(d, e.file, 1, lambda s: s.replace("sway_x", "wind"))
    with pytest.raises(CampaignError, match=re.escape("unknown column(s) ['wind']")):
        read_campaign(d)
    (d / e.file).unlink()
    with pytest.raises(CampaignError, match="data file .* not found"):
        read_campaign(d)


def test_atomic_io_helpers(tmp_path):
    """Writes replace whole files and folders; a failed write leaves the old version."""
    from crane_env.util.atomic import atomic_write_text, replace_dir

    p = tmp_path / "a" / "out.txt"
    atomic_write_text(p, "one")
    atomic_write_text(p, "two")
    assert p.read_text() == "two" and [q.name for q in p.parent.iterdir()] == ["out.txt"]
    target = tmp_path / "folder"
    for version in ("old", "new"):
        tmp = tmp_path / f".folder-{version}"
        tmp.mkdir()
        (tmp / "v.txt").write_text(version)
        replace_dir(tmp, target)
        assert (target / "v.txt").read_text() == version and not tmp.exists()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a", "folder"]  # nothing left aside
