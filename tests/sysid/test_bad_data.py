"""Bad field data is named, never diagnosed: the campaign reader's limits and refusals.

A small valid campaign (written directly, no simulation) is broken one way at a
time; each variant must stop :func:`read_campaign` with a :class:`CampaignError`
that names the file, the experiment, the column or key and, for CSV data, the row.
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from crane_env.datasheet.reader import default_datasheet_path
from crane_env.sysid.campaign import CampaignError, read_campaign
from crane_env.sysid.schema import ALL_COLUMNS, REQUIRED_COLUMNS, column_limits

G = 9.81  # [m/s^2]
N_ROWS = 20  # samples per record, 50 Hz
IDS = ("lift_a", "stop_b")
TOML = """crane = "reference.toml"
sample_rate = 50.0

[sensors.jib_imu]
position = 40.0

[sensors.tower_imu]
position = 27.0

[[experiment]]
id = "lift_a"
file = "lift_a.csv"
excitation = "lift_off"
payload_mass = 600.0
hook_mass = 150.0
rope_length = 15.0
sling_length = 2.0
trolley_position = 30.0

[[experiment]]
id = "stop_b"
file = "stop_b.csv"
excitation = "emergency_stop"
payload_mass = 600.0
hook_mass = 150.0
rope_length = 15.0
sling_length = 2.0
trolley_position = 30.0
slewing_speed = 0.08
"""


def _series(cmd: bool) -> tuple[list[str], np.ndarray]:
    """Header and rows of a record of the crane near rest (specific force +g along z)."""
    cols = [c for c in ALL_COLUMNS if cmd or not c.endswith("_cmd")]
    rng = np.random.default_rng(0)
    t = np.arange(N_ROWS) / 50.0
    base = {"t": t, "x_tr": 30.0 + 0 * t, "l": 15.0 + 0 * t, "gamma": 0.01 * t}
    data = np.column_stack([base.get(c, 1e-3 * rng.normal(size=N_ROWS)) for c in cols])
    data[:, cols.index("jib_acc_z")] += G
    data[:, cols.index("tower_acc_z")] += G
    return cols, data


def _write_csv(path: Path, cmd: bool) -> None:
    cols, data = _series(cmd)
    lines = [",".join(cols)] + [",".join(repr(float(v)) for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """The valid campaign: a lift-off (no commands) and an emergency stop (commands logged)."""
    d = tmp_path_factory.mktemp("good") / "camp"
    d.mkdir()
    shutil.copyfile(default_datasheet_path(), d / "reference.toml")
    (d / "campaign.toml").write_text(TOML)
    _write_csv(d / "lift_a.csv", cmd=False)
    _write_csv(d / "stop_b.csv", cmd=True)
    return d


@pytest.fixture
def bad(good, tmp_path) -> Path:
    """A fresh copy of the valid campaign, two levels below ``tmp_path``."""
    d = tmp_path / "site" / "camp"
    shutil.copytree(good, d)
    _write_csv(tmp_path / "x.csv", cmd=False)  # a valid record outside the campaign
    return d


# ------------------------------------------------------------------ editors
def toml(old: str, new: str, count: int = 1):
    def edit(d: Path) -> None:
        p = d / "campaign.toml"
        text = p.read_text()
        assert old in text, old
        p.write_text(text.replace(old, new, count))

    return edit


def cell(file: str, line: int, column: str, value: str):
    """Set one cell; ``line`` is the line number in the file (header = 1)."""

    def edit(d: Path) -> None:
        p = d / file
        lines = p.read_text().splitlines()
        j = lines[0].split(",").index(column)
        cells = lines[line - 1].split(",")
        cells[j] = value
        lines[line - 1] = ",".join(cells)
        p.write_text("\n".join(lines) + "\n")

    return edit


def line(file: str, n: int, fn):
    def edit(d: Path) -> None:
        p = d / file
        lines = p.read_text().splitlines()
        lines[n - 1] = fn(lines[n - 1])
        p.write_text("\n".join(lines) + "\n")

    return edit


def symlink_outside(d: Path) -> None:
    (d / "link.csv").symlink_to(d.parent.parent / "x.csv")
    toml('file = "lift_a.csv"', 'file = "link.csv"')(d)


def absolute_path(d: Path) -> None:
    toml('file = "lift_a.csv"', f'file = "{d.parent.parent / "x.csv"}"')(d)


def empty_csv(d: Path) -> None:
    (d / "lift_a.csv").write_text("")


def missing_file(d: Path) -> None:
    (d / "stop_b.csv").unlink()


def header_only(d: Path) -> None:
    p = d / "lift_a.csv"
    p.write_text(p.read_text().splitlines()[0] + "\n")


L, S, T = "lift_a.csv", "stop_b.csv", "campaign.toml"
# (case, edit, file named, experiment named, field named, row named or None, pattern)
CASES = [
    ("gyro_1e300", cell(L, 5, "jib_gyro_y", "1e300"), L, "lift_a", "jib_gyro_y", 5,
     r"1e300 rad/s outside the plausible range \[-10, 10\] rad/s"),
    ("nan", cell(L, 6, "tower_gyro_z", "nan"), L, "lift_a", "tower_gyro_z", 6, "must be finite"),
    ("inf", cell(L, 7, "jib_acc_x", "inf"), L, "lift_a", "jib_acc_x", 7, "must be finite"),
    ("overflow_to_inf", cell(S, 3, "l_dot", "1e400"), S, "stop_b", "l_dot", 3, "must be finite"),
    ("acc_100g", cell(L, 4, "tower_acc_z", "981.0"), L, "lift_a", "tower_acc_z", 4,
     r"outside the plausible range \[-49\.05, 49\.05\] m/s\^2"),
    ("sway_above_trolley", cell(L, 9, "sway_x", "2.0"), L, "lift_a", "sway_x", 9,
     "rope under tension hangs below the trolley"),
    ("slewing_rate", cell(L, 10, "gamma_dot", "1.0"), L, "lift_a", "gamma_dot", 10,
     r"\[-0\.168, 0\.168\] rad/s"),
    ("trolley_beyond_jib", cell(L, 8, "x_tr", "45.0"), L, "lift_a", "x_tr", 8,
     r"45\.0 m outside the plausible range \[-1, 41\] m"),
    ("rope_negative", cell(L, 11, "l", "-1.0"), L, "lift_a", "l", 11, r"\(0, 31\] m"),
    ("rope_zero", cell(S, 12, "l", "0.0"), S, "stop_b", "l", 12, r"\(0, 31\] m"),
    ("hoist_speed", cell(S, 13, "l_dot", "5.0"), S, "stop_b", "l_dot", 13, r"\[-1\.6, 1\.6\] m/s"),
    ("trolley_command", cell(S, 14, "x_tr_ddot_cmd", "10.0"), S, "stop_b", "x_tr_ddot_cmd", 14,
     r"\[-0\.8, 0\.8\] m/s\^2"),
    ("payload_90t", toml("payload_mass = 600.0", "payload_mass = 90000.0"), T, "lift_a",
     "payload_mass", None, r"90000\.0 kg above the load chart's 1900 kg .*maximum load 4000 kg"),
    ("payload_over_chart", toml("payload_mass = 600.0", "payload_mass = 2000.0"), T, "lift_a",
     "payload_mass", None, r"2000\.0 kg above the load chart's 1900 kg at trolley_position 30"),
    ("payload_negative", toml("payload_mass = 600.0", "payload_mass = -5.0"), T, "lift_a",
     "payload_mass", None, r"must be >= 0 kg, got -5\.0"),
    ("hook_negative", toml("hook_mass = 150.0", "hook_mass = -150.0"), T, "lift_a",
     "hook_mass", None, r"must be > 0, got -150\.0"),
    ("trolley_position_beyond_jib", toml("trolley_position = 30.0", "trolley_position = 45.0"),
     T, "lift_a", "trolley_position", None, r"45\.0 m outside the crane's range \[3\.0, 38\.5\]"),
    ("rope_length_too_long", toml("rope_length = 15.0", "rope_length = 50.0"), T, "lift_a",
     "rope_length", None, r"50\.0 m outside the crane's range \[2\.0, 30\.0\]"),
    ("slewing_speed_beyond_drive", toml("slewing_speed = 0.08", "slewing_speed = 1.0"), T,
     "stop_b", "slewing_speed", None, r"1\.0 rad/s beyond the slewing drive's max_speed 0\.084"),
    ("path_traversal", toml('file = "lift_a.csv"', 'file = "../../x.csv"'), T, "lift_a", "file",
     None, "outside the campaign directory"),
    ("path_traversal_via_subdir", toml('file = "lift_a.csv"', 'file = "sub/../../../x.csv"'), T,
     "lift_a", "file", None, "outside the campaign directory"),
    ("absolute_path", absolute_path, T, "lift_a", "file", None, "got the absolute path"),
    ("symlink_outside", symlink_outside, T, "lift_a", "file", None,
     "resolves to .*x.csv.*outside the campaign directory"),
    ("missing_file", missing_file, T, "stop_b", "stop_b.csv", None, "not found"),
    ("missing_column", line(L, 1, lambda s: s.replace("jib_gyro_x", "jib_gyro_q")), L, "lift_a",
     "jib_gyro_x", 1, r"missing required column\(s\) \['jib_gyro_x'\]"),
    ("unknown_column", line(L, 1, lambda s: s.replace("sway_x", "wind")), L, "lift_a", "wind", 1,
     "unknown column"),
    ("duplicate_column", line(L, 1, lambda s: s.replace("sway_x", "sway_y")), L, "lift_a",
     "sway_y", 1, "duplicate column"),
    ("short_row", line(S, 6, lambda s: s.rsplit(",", 1)[0]), S, "stop_b", "header", 6,
     r"\d+ fields, the header has \d+"),
    ("not_a_number", cell(L, 5, "gamma", "0,5"), L, "lift_a", "fields", 5, "the header has"),
    ("wrong_type_csv", cell(L, 5, "gamma", "abc"), L, "lift_a", "gamma", 5, "not a number: 'abc'"),
    ("empty_cell", cell(S, 7, "x_tr", ""), S, "stop_b", "x_tr", 7, "empty cell"),
    ("non_monotonic_t", cell(L, 8, "t", "0.0"), L, "lift_a", "'t'", 8, "time must increase"),
    ("repeated_t", cell(L, 8, "t", repr(5 / 50.0)), L, "lift_a", "'t'", 8, "time must increase"),
    ("empty_csv", empty_csv, L, "lift_a", "header", 1, "empty file"),
    ("header_only", header_only, L, "lift_a", "header", None, "no data rows after the header"),
    ("duplicate_id", toml('id = "stop_b"', 'id = "lift_a"'), T, "lift_a", "id", None,
     "duplicate experiment id"),
    ("wrong_type_toml", toml("payload_mass = 600.0", 'payload_mass = "600"'), T, "lift_a",
     "payload_mass", None, "must be a number, got str"),
    ("unknown_excitation", toml('excitation = "lift_off"', 'excitation = "jump"'), T, "lift_a",
     "excitation", None, r"unknown excitation 'jump'; expected one of"),
    ("unknown_key", toml("hook_mass = 150.0\n", "hook_mass = 150.0\ncolour = 1.0\n"), T,
     "lift_a", "colour", None, r"unknown key\(s\) \['colour'\]"),
    ("missing_key", toml("sling_length = 2.0\n", ""), T, "lift_a", "sling_length", None,
     "missing key"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("edit", "file", "exp_id", "field", "row", "pattern"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_malformed_campaign_is_named(bad, edit, file, exp_id, field, row, pattern):
    edit(bad)
    with pytest.raises(CampaignError) as ei:
        read_campaign(bad)
    msg = str(ei.value)
    assert str(bad / file) in msg or str((bad / file).resolve()) in msg, msg  # the file
    assert f"experiment {exp_id!r}" in msg, msg
    assert field in msg, msg
    if row is not None:
        assert f"row {row}" in msg, msg
    assert re.search(pattern, msg), msg


def test_at_least_twenty_variants():
    assert len(CASES) >= 20 and len({c[0] for c in CASES}) == len(CASES)


def test_valid_campaign_reads_clean(good):
    c = read_campaign(good)
    assert c.ids == list(IDS) and c.flags == []
    assert len(c.experiments[0]) == N_ROWS and c.experiments[0].gaps == []
    assert all(c.experiments[1].has(k) for k in REQUIRED_COLUMNS)
    assert read_campaign(good, outliers="flag").flags == []


def test_limits_are_data_with_reasons(params):
    lims = {lim.group: lim for lim in column_limits(params)}
    assert all(lim.reason and lim.unit for lim in lims.values())
    assert (lims["gyro"].low, lims["gyro"].high) == (-10.0, 10.0)
    assert lims["acc"].high == pytest.approx(5 * G)
    assert lims["sway"].high == pytest.approx(math.pi / 2)
    assert lims["trolley_position"].high == pytest.approx(params.l_j + 1.0)
    assert lims["rope_length"].low_open and lims["rope_length"].high == pytest.approx(
        params.hoist.max_position + 1.0
    )
    assert lims["slewing_speed"].high == pytest.approx(2 * params.slewing.max_speed)
    emergency = params.slewing.emergency_deceleration
    assert lims["slewing_command"].high == pytest.approx(2 * emergency)
    covered = {c for lim in lims.values() for c in lim.columns}
    assert covered == set(ALL_COLUMNS) - {"t", "gamma"}  # the slewing ring turns without end
    # without a data sheet only the sensor limits and a positive rope length remain
    assert {lim.group for lim in column_limits(None)} == {"gyro", "acc", "sway", "rope_length"}


def test_no_data_sheet_still_rejects_impossible_sensors(bad):
    cell(L, 5, "jib_gyro_y", "1e300")(bad)
    with pytest.raises(CampaignError, match=r"row 5, column 'jib_gyro_y'"):
        read_campaign(bad, check_crane=False)


def test_flag_mode_names_and_keeps(bad):
    cell(L, 5, "jib_gyro_y", "1e300")(bad)
    cell(L, 9, "jib_gyro_y", "-20.0")(bad)
    cell(L, 12, "x_tr", "45.0")(bad)
    toml("payload_mass = 600.0", "payload_mass = 2000.0")(bad)
    with pytest.raises(CampaignError, match="payload_mass"):
        read_campaign(bad)  # default: error
    c = read_campaign(bad, outliers="flag")
    assert c.ids == list(IDS)  # nothing excluded
    f_payload, f_gyro, f_trolley = c.flags
    assert "experiment 'lift_a'" in f_payload and "payload_mass 2000.0 kg" in f_payload
    assert "1900 kg" in f_payload and "experiment kept" in f_payload
    assert str(bad / L) in f_gyro and "column 'jib_gyro_y', rows 5, 9" in f_gyro
    assert "2 sample(s)" in f_gyro and "extreme 1e+300 rad/s" in f_gyro and "dropped" in f_gyro
    assert "column 'x_tr', row 12" in f_trolley and "45 m" in f_trolley
    e = c.experiment("lift_a")
    assert e.payload_mass == 2000.0  # the operating point is kept as recorded
    assert len(e) == N_ROWS - 3 and not set(e.rows) & {5, 9, 12}
    assert np.abs(e.column("jib_gyro_y")).max() < 1.0
    assert len(e.gaps) == 3  # each dropped sample is a gap in t
    assert len(c.experiment("stop_b")) == N_ROWS and c.experiment("stop_b").gaps == []


def test_flag_mode_excludes_an_experiment_without_plausible_samples(bad):
    p = bad / S
    lines = p.read_text().splitlines()
    j = lines[0].split(",").index("tower_acc_z")
    for i in range(1, len(lines)):
        cells = lines[i].split(",")
        cells[j] = "1000.0"  # a unit error: the whole column beyond 5 g
        lines[i] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    c = read_campaign(bad, outliers="flag")
    assert c.ids == ["lift_a"]
    assert "rows 2, 3, 4, 5, 6 and 15 more" in c.flags[0]
    assert "experiment 'stop_b': experiment excluded, 0 of 20 samples" in c.flags[1]
    (bad / L).write_text(p.read_text())  # the other one too: nothing left
    with pytest.raises(CampaignError, match="no experiment left"):
        read_campaign(bad, outliers="flag")


def test_flag_mode_does_not_pass_malformed_files(bad):
    cell(L, 6, "tower_gyro_z", "nan")(bad)
    with pytest.raises(CampaignError, match="must be finite"):
        read_campaign(bad, outliers="flag")
    with pytest.raises(ValueError, match="outliers must be one of"):
        read_campaign(bad, outliers="drop")


def test_path_inside_campaign_is_allowed(bad):
    (bad / "data").mkdir()
    (bad / L).rename(bad / "data" / L)
    (bad / "alias.csv").symlink_to(bad / S)  # a link that stays inside
    toml('file = "lift_a.csv"', 'file = "data/../data/lift_a.csv"')(bad)
    toml('file = "stop_b.csv"', 'file = "alias.csv"')(bad)
    c = read_campaign(bad)
    assert c.experiment("lift_a").path == str((bad / "data" / L).resolve())


def test_identify_cli_flag_outliers(bad, monkeypatch):
    from crane_env.cli import identify as cli

    cell(L, 5, "jib_gyro_y", "1e300")(bad)
    seen = {}

    class Result:
        report = {"verdict": "none", "findings": [], "base": {"notes": ["a note"]}}
        seconds = 0.0

    def fake_identify(campaign, ext, **kw):
        seen["campaign"] = campaign
        return Result()

    monkeypatch.setattr(cli, "identify", fake_identify)
    monkeypatch.setattr(cli, "write_outputs", lambda res, *a: seen.setdefault("res", res))
    ap = argparse.ArgumentParser()
    cli.register(ap.add_subparsers())
    assert ap.parse_args(["identify", str(bad)]).flag_outliers is False
    args = ap.parse_args(["identify", str(bad), "--flag-outliers"])
    assert cli.run(args) == 0
    camp = seen["campaign"]
    assert len(camp.flags) == 1 and "jib_gyro_y" in camp.flags[0]
    notes = seen["res"].report["base"]["notes"]
    assert notes == [f"outlier flagged: {camp.flags[0]}", "a note"]
