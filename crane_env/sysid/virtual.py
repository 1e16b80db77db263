"""The virtual instrumented crane: campaigns in the measurement format, from the model.

:func:`make_campaign` simulates a grid (or an explicit plan) of operating points and
excitations with :class:`crane_env.model.simulation.CraneModel` and writes a campaign
directory that the reader (:func:`crane_env.sysid.campaign.read_campaign`) and every
identification tool read like measured data. Deterministic from ``seed``.

The pieces: :mod:`crane_env.sysid.excitations` simulates one record (the
excitations of ``docs/measurements.md``), :mod:`crane_env.sysid.recording` samples
it into measurement columns (the logger), and this module draws the operating
points and the true structure and writes the campaign.

Realistic by default: the built crane is not its data sheet (every stiffness that
the eq. (54) calibration fits, :data:`crane_env.sysid.calibration.STIFFNESS_NAMES`,
drawn uniformly within +-:data:`STIFFNESS_SPREAD` from the seed), each IMU is
mounted with a small misalignment (:data:`MISALIGNMENT`), every measured column
carries noise and a per-record bias (encoders quantised, drive speeds as the
converters report them) and the analog channels pass the logger's anti-alias
low-pass before sampling (:mod:`crane_env.sysid.recording`). ``ideal=True``: the
data sheet's structure, exact drive columns, IMU axes along the structure's, no
filter (IMU and rope-angle noise and bias only), as unit tests need.

Hidden effects: ``model_factory(params, op) -> CraneModel`` builds every model
(e.g. with a model extension switched on), ``stiffness_factors`` fix the true
structure's stiffness factors, ``true_structure`` changes the true parameters
further (:mod:`crane_env.sysid.decoys`), and ``damping`` gives modal damping ratios
per mode kind (eq. 40). The truth stays in the returned :class:`VirtualCampaign`;
nothing of it is written into the campaign directory.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from crane_env.model.parameters import CraneParameters, OperatingPoint
from crane_env.model.simulation import CraneModel
from crane_env.sysid.calibration import STIFFNESS_NAMES
from crane_env.sysid.campaign import (
    EXCITATIONS,
    Campaign,
    Experiment,
    Sensor,
    check_sensor_positions,
    read_campaign,
    write_campaign,
)
from crane_env.sysid.excitations import (
    STRUCTURAL_KINDS,
    SimulatedRun,
    apply_damping,
    damping_ratios,
    relative_equilibrium,
    simulate_experiment,
)
from crane_env.sysid.recording import (
    CUTOFF_FRACTION,
    DEFAULT_BIAS,
    DEFAULT_NOISE,
    ENCODER_RESOLUTION,
    FILTER_ORDER,
    IDEAL_BIAS,
    IDEAL_NOISE,
    REALISTIC_BIAS,
    REALISTIC_NOISE,
    drop_rows,
    noise_spec,
    record_columns,
    rotation_matrix,
)

ModelFactory = Callable[[CraneParameters, OperatingPoint], CraneModel]
#: ``(operating point, excitation)`` pairs of a campaign; point keys as in :func:`operating_grid`.
Plan = Sequence[tuple[Mapping[str, float], str]]

#: Default grid of operating points (filtered by the load chart).
DEFAULT_GRID: dict[str, tuple[float, ...]] = {
    "payload": (300.0, 600.0, 1000.0),
    "trolley": (15.0, 25.0, 35.0),
    "rope": (10.0, 20.0),
    "sling": (2.0,),
}
#: Half-width of the uniform draw of each true stiffness factor (realistic campaigns):
#: lattice joints, bolt preload, guy-rod tension and foundation make a built crane's
#: stiffnesses differ from its data sheet's by tens of per cent.
STIFFNESS_SPREAD = 0.2
#: Half-width [rad] of the uniform draw of each component of an IMU's misalignment
#: rotation vector: 0.3 deg, what a bracket bolted to a lattice chord achieves without
#: alignment tooling.
MISALIGNMENT = math.radians(0.3)
#: Spawn key of the seed's stream for the campaign-wide draws (structure, misalignment),
#: apart from the streams of the experiments.
_CAMPAIGN_STREAM = 1 << 20


@dataclass
class VirtualCampaign:
    """What :func:`make_campaign` made: the directory, the campaign read back, the truth.

    ``truth``: experiment id -> what is hidden in its file (stiffness factors,
    damping, the model factory's name, the experiment's seed, the bias drawn per
    column). Campaign-wide: ``stiffness_factors`` (true / data sheet, every name of
    :data:`crane_env.sysid.calibration.STIFFNESS_NAMES`), ``imu_rotations`` (rotation
    vectors [rad] of each IMU's axes: ``misalignment`` and a deliberate ``mounting``)
    and ``instruments`` (the logger's noise, bias, resolution, anti-alias cutoff).
    """

    path: Path
    campaign: Campaign
    params: CraneParameters  # the true structure
    truth: dict[str, dict] = field(default_factory=dict)
    model_factory: ModelFactory | None = None
    damping: Mapping[str, float] | float | None = None
    stiffness_factors: dict[str, float] = field(default_factory=dict)
    imu_rotations: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    instruments: dict = field(default_factory=dict)
    ideal: bool = False


def default_factory(params: CraneParameters, op: OperatingPoint, dt: float = 0.01) -> CraneModel:
    """The base model (no extensions)."""
    return CraneModel(params, op, dt=dt)


def true_modes(
    exp: Experiment,
    params: CraneParameters,
    model_factory: ModelFactory | None = None,
    damping: Mapping[str, float] | float | None = None,
):
    """The model's modes (eq. 55) at an experiment's operating point during the record.

    ``set_down`` records vibrate with the hook only; the others with the
    payload (:meth:`Experiment.modal_operating_point`); trolley and rope as
    measured at the start of the free-vibration window
    (:func:`crane_env.sysid.estimators.free_window`; after a manoeuvre they differ
    from the metadata). Returns a :class:`crane_env.modal.analysis.ModalResult` with the
    ``damping_ratios`` of ``damping`` per mode.
    """
    from crane_env.modal.analysis import modal_analysis
    from crane_env.sysid.estimators import window_position

    factory = model_factory or default_factory
    model = factory(params, exp.modal_operating_point())
    x_tr, l = window_position(exp)
    res = modal_analysis(model, x_tr, l, check=False)
    if damping is not None:
        z = damping_ratios(res.kinds, damping)
        res = modal_analysis(model, x_tr, l, damping_ratios=z, check=False)
    return res


# ================================================================== grid
def operating_grid(params: CraneParameters, grid: Mapping[str, Sequence[float]] | None = None,
                   hook: float | None = None) -> list[dict]:  # fmt: skip
    """Full-factorial operating points within travel, hoist range, sling range and load chart.

    ``grid`` keys: ``payload`` [kg], ``trolley`` [m], ``rope`` [m], ``sling`` [m];
    missing keys take :data:`DEFAULT_GRID`. Points above the load chart are left out.
    """
    from crane_env.modal.analysis import check_operating_point

    g = {**DEFAULT_GRID, **(grid or {})}
    unknown = set(g) - set(DEFAULT_GRID)
    if unknown:
        raise ValueError(f"unknown grid key(s) {sorted(unknown)}; allowed {sorted(DEFAULT_GRID)}")
    hook = params.hook_mass if hook is None else float(hook)
    pts = []
    for m, x, l, s in itertools.product(g["payload"], g["trolley"], g["rope"], g["sling"]):
        check_operating_point(params, m, x, l, hook, s, load_chart=False)
        if m <= params.max_payload(x) * (1 + 1e-12):
            pts.append({"payload_mass": float(m), "trolley_position": float(x),
                        "rope_length": float(l), "sling_length": float(s),
                        "hook_mass": hook})  # fmt: skip
    if not pts:
        raise ValueError("no operating point of the grid lies within the load chart")
    return pts


def checked_plan(params: CraneParameters, plan: Plan, hook: float | None = None) -> list:
    """Explicit ``(point, excitation)`` pairs, points completed and checked.

    A point needs ``payload_mass``, ``trolley_position``, ``rope_length`` [kg, m];
    ``sling_length`` (default 2 m) and ``hook_mass`` (default ``hook`` or the data
    sheet's) are filled in. Working ranges are checked, the load chart is not.
    """
    from crane_env.modal.analysis import check_operating_point

    out = []
    for pt, exc in plan:
        if exc not in EXCITATIONS:
            raise ValueError(f"unknown excitation {exc!r}; expected one of {EXCITATIONS}")
        h = params.hook_mass if hook is None else float(hook)
        p = {"payload_mass": float(pt["payload_mass"]),
             "trolley_position": float(pt["trolley_position"]),
             "rope_length": float(pt["rope_length"]),
             "sling_length": float(pt.get("sling_length", 2.0)),
             "hook_mass": float(pt.get("hook_mass", h))}  # fmt: skip
        check_operating_point(params, p["payload_mass"], p["trolley_position"],
                              p["rope_length"], p["hook_mass"], p["sling_length"],
                              load_chart=False)  # fmt: skip
        if exc in ("lift_off", "set_down") and p["payload_mass"] <= 0:
            raise ValueError(f"{exc} needs a payload, got {pt}")
        out.append((p, exc))
    if not out:
        raise ValueError("the plan holds no experiment")
    return out


def grid_pairs(points: list[dict], excitations: Sequence[str], n_experiments: int | None,
               pick_seq: np.random.SeedSequence) -> list:  # fmt: skip
    """``(point, excitation)`` pairs of a grid: all, or ``n_experiments`` drawn."""
    pairs = [(p, e) for p in points for e in excitations
             if not (e in ("lift_off", "set_down") and p["payload_mass"] <= 0)]  # fmt: skip
    if not pairs:
        raise ValueError("no (operating point, excitation) pair is possible")
    if n_experiments is None:
        return pairs
    if n_experiments < 1:
        raise ValueError(f"n_experiments must be >= 1, got {n_experiments}")
    rng = np.random.default_rng(pick_seq)
    chosen = []
    for i in range(n_experiments):
        e = excitations[i % len(excitations)]
        cands = [p for p in points
                 if not (e in ("lift_off", "set_down") and p["payload_mass"] <= 0)]  # fmt: skip
        if not cands:
            cands, e = [pairs[0][0]], pairs[0][1]
        chosen.append((cands[int(rng.integers(len(cands)))], e))
    return chosen


def true_structure_draw(seed: int, spread: float, misalignment: float) -> tuple[dict, dict]:
    """The seed's stiffness factors (uniform in ``1 +- spread``) and IMU misalignments.

    Returns ``({name: factor}, {imu: rotation vector [rad]})``; the components of each
    rotation vector are uniform in ``+-misalignment``. The same seed gives the same
    draws whatever the campaign's size.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_CAMPAIGN_STREAM,)))
    u = rng.uniform(-1.0, 1.0, len(STIFFNESS_NAMES))
    m = rng.uniform(-1.0, 1.0, (2, 3))
    factors = {n: 1.0 + spread * float(v) for n, v in zip(STIFFNESS_NAMES, u, strict=True)}
    return factors, {"jib_imu": misalignment * m[0], "tower_imu": misalignment * m[1]}


def make_campaign(
    out_dir: str | Path,
    crane_path: str | Path | None = None,
    seed: int = 0,
    grid: Mapping[str, Sequence[float]] | None = None,
    excitations: Sequence[str] = EXCITATIONS,
    n_experiments: int | None = None,
    noise: Mapping[str, float] | float | None = 1.0,
    bias: Mapping[str, float] | float | None = 1.0,
    duration: float = 20.0,
    sample_rate: float = 50.0,
    damping: Mapping[str, float] | float | None = None,
    model_factory: ModelFactory | None = None,
    stiffness_factors: Mapping[str, float] | None = None,
    jib_imu: float | None = None,
    tower_imu: float | None = None,
    sway: bool = True,
    slewing_speed: float | None = None,
    gaps: int = 0,
    hook_mass: float | None = None,
    free_decay_energy: tuple[float, float] = (30.0, 20.0),
    overwrite: bool = True,
    description: str | None = None,
    *,
    ideal: bool = False,
    plan: Plan | None = None,
    stiffness_spread: float = STIFFNESS_SPREAD,
    misalignment: float | None = None,
    imu_mounting: Mapping[str, Sequence[float]] | None = None,
    resolution: Mapping[str, float] | None = None,
    anti_alias: float | None = None,
    true_structure: Callable[[CraneParameters], CraneParameters] | None = None,
) -> VirtualCampaign:
    """Simulate and write a virtual measurement campaign.

    Parameters
    ----------
    out_dir
        Campaign directory to write (atomically; replaced if it holds a campaign
        and ``overwrite``).
    crane_path
        Data sheet (default: the embedded reference); copied into the campaign.
    seed
        Everything random (grid draw, true structure, noise, bias, disturbances)
        follows from it.
    grid
        Operating points, see :func:`operating_grid`.
    excitations
        Excitations to use (subset of :data:`crane_env.sysid.campaign.EXCITATIONS`).
    n_experiments
        ``None``: every grid point with every excitation (lift-off and set-down
        skipped at payload 0). Otherwise that many (point, excitation) pairs
        drawn from the seed, excitations cycling in order.
    noise, bias
        White-noise / constant-bias standard deviation per channel group (dict with
        keys among ``gyro`` [rad/s], ``acc`` [m/s^2], ``sway`` [rad] and the drive
        columns [rad, rad/s, m, m/s]), or a factor on the defaults of
        :mod:`crane_env.sysid.recording` (``REALISTIC_NOISE`` / ``REALISTIC_BIAS``;
        ideal: ``IDEAL_NOISE`` / ``IDEAL_BIAS``); ``None`` or 0: none.
    duration
        Record length [s] (a multiple of 0.1 s).
    sample_rate
        [Hz]; the sample period must be a multiple of the model's step (0.01 s).
    damping
        Modal damping ratios by mode kind, see :func:`damping_ratios`
        (e.g. ``{"structural": 0.02, "pendulum": 0.005}``); set as the model's
        damping matrix (eq. 40) at each experiment's initial operating point.
    model_factory
        ``(params, op) -> CraneModel`` for every simulated model (hidden
        effects); default :func:`default_factory`.
    stiffness_factors
        Factors on the true structure's stiffnesses (keys among ``c_tx, c_ty,
        c_tz, c_jy, i_zz_j``) that the data sheet in the campaign does not know;
        they replace the seed's draws for their keys.
    jib_imu, tower_imu
        Sensor positions [m] (default jib tip, tower top); the tower IMU must
        lie on the elastic upper tower part.
    sway
        Write the ``sway_x``/``sway_y`` columns.
    slewing_speed
        Speed before an emergency stop [rad/s] (default the drive's maximum).
    gaps
        Number of gaps (runs of 2-10 missing rows) per experiment.
    hook_mass
        Hook mass [kg] of every point (default the data sheet's).
    free_decay_energy
        ``(pendulum, structural)`` energy [J] per mode of a ``free_decay``
        (each mode gets a seeded 30-100 % of it).
    ideal
        The ideal crane and logger (module docstring) instead of the realistic ones.
    plan
        Explicit ``(point, excitation)`` pairs (:func:`checked_plan`); replaces
        ``grid``, ``excitations`` and ``n_experiments``.
    stiffness_spread
        Half-width of the true stiffness factors' uniform draw (realistic only).
    misalignment
        Half-width [rad] of each component of an IMU's misalignment rotation vector
        (default :data:`MISALIGNMENT`; ideal: 0).
    imu_mounting
        Rotation vectors [rad] of a deliberate mounting rotation per IMU
        (``jib_imu``, ``tower_imu``), on top of the misalignment.
    resolution
        Encoder quanta [rad, m] by drive column (default
        :data:`~crane_env.sysid.recording.ENCODER_RESOLUTION`; ideal: none).
    anti_alias
        Cutoff [Hz] of the logger's 4th-order Butterworth low-pass of the IMU and
        rope-angle channels, run causally at the simulation step before sampling
        (default ``0.4 * sample_rate``; ideal: none); 0: none.
    true_structure
        ``params -> params``: the true crane from the data sheet's parameters
        (after the stiffness factors), e.g. a different jib mass distribution.

    Returns
    -------
    VirtualCampaign
    """
    from crane_env.datasheet.structure import load_parameters

    if crane_path is None:
        crane_path = Path(__file__).parents[1] / "datasheet" / "data" / "reference.toml"
    crane_path = Path(crane_path).resolve()
    sheet_params = load_parameters(crane_path)
    half = (0.0 if ideal else MISALIGNMENT) if misalignment is None else float(misalignment)
    if not (math.isfinite(stiffness_spread) and 0.0 <= stiffness_spread < 1.0):
        raise ValueError(f"stiffness_spread must lie in [0, 1), got {stiffness_spread}")
    factors, mis = true_structure_draw(seed, 0.0 if ideal else stiffness_spread, half)
    unknown = set(stiffness_factors or {}) - set(STIFFNESS_NAMES)
    if unknown:
        raise ValueError(f"unknown stiffness name(s) {sorted(unknown)}; {STIFFNESS_NAMES}")
    factors.update({k: float(v) for k, v in (stiffness_factors or {}).items()})
    scaled = any(v != 1.0 for v in factors.values())
    params = sheet_params.scaled(**factors) if scaled else sheet_params
    if true_structure is not None:
        params = true_structure(params)
    s_jib = params.l_j if jib_imu is None else float(jib_imu)
    s_tower = params.h_tl + params.h_tu if tower_imu is None else float(tower_imu)
    check_sensor_positions(params, s_jib, s_tower, where="make_campaign")
    if not (math.isfinite(sample_rate) and sample_rate > 0):
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate}")
    noise_d = noise_spec(noise, IDEAL_NOISE if ideal else REALISTIC_NOISE)
    bias_d = noise_spec(bias, IDEAL_BIAS if ideal else REALISTIC_BIAS)
    res_d = dict(({} if ideal else ENCODER_RESOLUTION) if resolution is None else resolution)
    cutoff = (None if ideal else CUTOFF_FRACTION * sample_rate) if anti_alias is None else (
        float(anti_alias) or None)  # fmt: skip
    mount = {k: np.asarray(v, dtype=float) for k, v in (imu_mounting or {}).items()}
    bad_imu = set(mount) - {"jib_imu", "tower_imu"}
    if bad_imu:
        raise ValueError(f"unknown IMU(s) {sorted(bad_imu)}; expected jib_imu, tower_imu")
    rot_truth = {k: {"misalignment": mis[k].tolist(),
                     "mounting": mount.get(k, np.zeros(3)).tolist()} for k in mis}  # fmt: skip
    rotations = None
    if half > 0 or mount:
        rotations = {k: rotation_matrix(mount.get(k, np.zeros(3))) @ rotation_matrix(mis[k])
                     for k in mis}  # fmt: skip
    damping_ratios(("tower_bending",), damping)  # validates the keys early
    root = np.random.SeedSequence(seed)
    pick_seq, *_ = root.spawn(1)
    if plan is not None:
        if grid or n_experiments is not None:
            raise ValueError("give either a plan or a grid (with n_experiments), not both")
        pairs = checked_plan(params, plan, hook_mass)
    else:
        bad = [e for e in excitations if e not in EXCITATIONS]
        if bad or not excitations:
            raise ValueError(f"unknown excitation(s) {bad}; expected a subset of {EXCITATIONS}")
        pairs = grid_pairs(operating_grid(params, grid, hook_mass), excitations, n_experiments,
                           pick_seq)  # fmt: skip
    dt_model = 0.01
    per = 1.0 / sample_rate
    if per < dt_model - 1e-12:
        dt_model = per

    factory_fn = model_factory or (lambda p, o: default_factory(p, o, dt_model))

    def factory(op: OperatingPoint) -> CraneModel:
        return factory_fn(params, op)

    exp_seqs = root.spawn(len(pairs) + 1)[1:]
    experiments: list[Experiment] = []
    truth: dict[str, dict] = {}
    counts: dict[str, int] = {}
    for (pt, exc), sq in zip(pairs, exp_seqs, strict=True):
        rng = np.random.default_rng(sq)
        run, meta = simulate_experiment(
            exc, params, pt, duration, rng, factory, damping, slewing_speed,
            free_decay_energy=free_decay_energy,
        )  # fmt: skip
        drawn: dict[str, float] = {}
        cols = record_columns(run, s_jib, s_tower, sample_rate, rng, noise_d, bias_d, sway,
                              cmd=exc in ("maneuver", "emergency_stop"), resolution=res_d,
                              cutoff=cutoff, rotations=rotations, drawn=drawn)  # fmt: skip
        if gaps:
            cols = drop_rows(cols, rng, gaps)
        base = (f"{exc}_{pt['payload_mass']:.0f}kg_x{pt['trolley_position']:g}"
                f"_l{pt['rope_length']:g}")  # fmt: skip
        counts[base] = counts.get(base, 0) + 1
        eid = base if counts[base] == 1 else f"{base}_{counts[base]}"
        exp = Experiment(
            id=eid,
            file=f"{eid}.csv",
            excitation=exc,
            payload_mass=pt["payload_mass"],
            hook_mass=pt["hook_mass"],
            rope_length=pt["rope_length"],
            sling_length=pt["sling_length"],
            trolley_position=pt["trolley_position"],
            slewing_speed=meta["slewing_speed"],
            description=meta.get("description", ""),
            nominal_dt=1.0 / sample_rate,
        ).with_data(cols)
        experiments.append(exp)
        truth[eid] = {
            "seed": int(sq.generate_state(1)[0]),
            "stiffness_factors": dict(stiffness_factors or {}) if ideal else dict(factors),
            "damping": damping if not isinstance(damping, Mapping) else dict(damping),
            "model_factory": getattr(model_factory, "__name__", repr(model_factory))
            if model_factory is not None else None,
            "bias": {k: float(v) for k, v in drawn.items()},
        }  # fmt: skip
    campaign = Campaign(
        crane=str(crane_path),
        sample_rate=float(sample_rate),
        sensors={"jib_imu": Sensor("jib_imu", s_jib), "tower_imu": Sensor("tower_imu", s_tower)},
        experiments=experiments,
        description=description
        or f"virtual campaign (crane_env.sysid.virtual, seed {seed}): "
        f"{len(experiments)} experiments",
    )
    path = write_campaign(out_dir, campaign, copy_crane=True, overwrite=overwrite)
    instruments = {"noise": noise_d, "bias": bias_d, "resolution": res_d, "anti_alias_cutoff":
                   cutoff, "filter_order": FILTER_ORDER if cutoff else 0}  # fmt: skip
    return VirtualCampaign(path, read_campaign(path), params, truth, model_factory, damping,
                           stiffness_factors=dict(factors), imu_rotations=rot_truth,
                           instruments=instruments, ideal=ideal)  # fmt: skip


# ======================================================= acceptance campaigns
#: Magnitude range of each hidden effect's main parameter in :func:`hidden_effect_campaign`
#: (drawn uniformly from the seed), as on real cranes: structural damping of bolted steel
#: lattices 0.5-3 %; payload pendulum damping by air drag and rope friction 0.2-1 %;
#: frequency-converter drives following their set point with 0.1-0.5 s; a steel hoist
#: rope (12-14 mm) 3e6-6e6 N EA per fall; slewing gears (ring, pinion, gearbox and
#: motor brake) of 1e8-4e8 N m/rad at the platform; a jib whose vertical bending
#: stiffness is 50-100 % of its section properties' (joint slip, bolted connections).
HIDDEN_RANGES: dict[str, tuple[float, float]] = {
    "structural_damping": (0.005, 0.03), "pendulum_damping": (0.002, 0.01),
    "drive_lag": (0.1, 0.5), "rope_elasticity": (3e6, 6e6),
    "slewing_compliance": (1e8, 4e8), "jib_radial_bending": (0.5, 1.0),
}  # fmt: skip
#: The ranges of ``hidden_effect_campaign(..., ideal=True)``: each effect made large
#: enough to be detected on the small ideal campaign (a soft fibre rope, a soft gear,
#: a soft jib).
IDEAL_HIDDEN_RANGES: dict[str, tuple[float, float]] = {
    "structural_damping": (0.01, 0.03), "pendulum_damping": (0.015, 0.04),
    "drive_lag": (0.2, 0.6), "rope_elasticity": (0.6e6, 1.5e6),
    "slewing_compliance": (2e7, 6e7), "jib_radial_bending": (0.3, 0.7),
}  # fmt: skip
#: Excitations of a field campaign (as a crane is tested on site).
FIELD_EXCITATIONS = ("lift_off", "emergency_stop", "set_down")
#: Values of the sweeps of :func:`field_plan` [kg, m, m].
FIELD_SWEEPS: dict[str, tuple[float, ...]] = {
    "payload": (100.0, 300.0, 600.0, 1000.0, 1500.0, 2000.0),
    "trolley": (5.0, 15.0, 25.0, 30.0, 35.0, 38.0),
    "rope": (10.0, 12.0, 15.0, 20.0, 25.0),
}
#: Records of a field campaign [s]: about five periods of the longest pendulum.
FIELD_DURATION = 50.0


def field_plan(params: CraneParameters, rng: np.random.Generator, n_experiments: int = 24,
               excitations: Sequence[str] = FIELD_EXCITATIONS, hook_mass: float | None = None,
               sling_length: float = 2.0) -> list:  # fmt: skip
    """A field campaign's plan: sweeps of payload, trolley position and rope length.

    From a base point drawn from ``rng`` (payload 600 or 1000 kg, trolley 30 or 35 m,
    rope 15 or 20 m): a payload sweep, a trolley sweep and a rope sweep through it
    (:data:`FIELD_SWEEPS`, within the load chart), interleaved in a seeded order,
    then random points of the sweeps' values. Each point gets every excitation but
    ``set_down``; about one experiment in eight is a set-down at a point of its own.
    Returns ``n_experiments`` ``(point, excitation)`` pairs (see :func:`checked_plan`).
    """
    if n_experiments < 1:
        raise ValueError(f"n_experiments must be >= 1, got {n_experiments}")
    bad = [e for e in excitations if e not in EXCITATIONS]
    if bad or not excitations:
        raise ValueError(f"unknown excitation(s) {bad}; expected a subset of {EXCITATIONS}")
    hook = params.hook_mass if hook_mass is None else float(hook_mass)
    each = [e for e in excitations if e != "set_down"]
    n_set = 0
    if "set_down" in excitations:
        n_set = n_experiments if not each else (
            max(1, round(n_experiments / 8)) if n_experiments > len(each) else 0)  # fmt: skip
    n_pts = math.ceil((n_experiments - n_set) / len(each)) if each else 0

    def ok(p: tuple[float, float, float]) -> bool:
        return p[0] > 0 and p[0] <= params.max_payload(p[1]) * (1 + 1e-12)

    p0 = float(rng.choice([600.0, 1000.0]))
    x0 = float(rng.choice([30.0, 35.0]))
    l0 = float(rng.choice([15.0, 20.0]))
    sweeps = [[(m, x0, l0) for m in FIELD_SWEEPS["payload"]],
              [(p0, x, l0) for x in FIELD_SWEEPS["trolley"]],
              [(p0, x0, l) for l in FIELD_SWEEPS["rope"]]]  # fmt: skip
    for s in sweeps:
        rng.shuffle(s)
    order = [(p0, x0, l0)] + [p for trio in itertools.zip_longest(*sweeps) for p in trio if p]
    pts: list[tuple[float, float, float]] = []
    for p in order:
        if ok(p) and p not in pts:
            pts.append(p)
    combos = [p for p in itertools.product(*FIELD_SWEEPS.values()) if ok(p)]
    extra = [combos[i] for i in rng.permutation(len(combos))]
    spare = [p for p in extra if p not in pts]
    pts += spare[: max(0, n_pts - len(pts))]
    downs = [p for p in extra if p not in pts[:n_pts]][:n_set]
    if len(downs) < n_set:  # a small grid: set-downs at points of the sweeps
        downs += [pts[i % len(pts)] for i in range(n_set - len(downs))]

    def point(p):
        return {"payload_mass": p[0], "trolley_position": p[1], "rope_length": p[2],
                "sling_length": sling_length, "hook_mass": hook}  # fmt: skip

    pairs = [(point(p), e) for p in pts[:n_pts] for e in each]
    pairs = pairs[: n_experiments - n_set] + [(point(p), "set_down") for p in downs]
    return checked_plan(params, pairs, hook)


def hidden_effect_campaign(
    out_dir: str | Path, seed: int, names: Sequence[str] = (), ideal: bool = False, **kw
) -> tuple[VirtualCampaign, dict[str, dict[str, float]]]:
    """Virtual campaign with extensions ``names`` hidden (identify's acceptance test).

    Realistic (default): from ``seed``, each effect's main parameter uniformly in
    :data:`HIDDEN_RANGES` (others at their defaults) and a field campaign's plan
    (:func:`field_plan`, ``n_experiments`` of ``kw``, default 24: lift-offs,
    emergency stops from the drive's full speed and set-downs over payload,
    trolley position and rope length) of :data:`FIELD_DURATION` records, on the
    realistic crane and logger of :func:`make_campaign`.

    ``ideal=True``: the small campaign of unit tests: magnitudes in
    :data:`IDEAL_HIDDEN_RANGES`, an operating grid of 2 of the payloads
    300 / 600 / 1000 kg, 3 of the trolley positions 15-35 m and 2 of the rope
    lengths 8 / 10 / 12 m; 6 experiments of 20 s (emergency stop at 0.04 rad/s,
    free decay, manoeuvre) on the ideal crane and logger.

    ``names = ()``: the base model with no damping. ``kw`` goes to
    :func:`make_campaign`. Returns the campaign and the hidden effects
    ``{name: {main parameter: value}}``.
    """
    from crane_env.datasheet.structure import load_parameters
    from crane_env.model.extensions import get_extension
    from crane_env.model.extensions import model_factory as effects_factory

    ranges = IDEAL_HIDDEN_RANGES if ideal else HIDDEN_RANGES
    rng = np.random.default_rng(seed)
    effects: dict[str, dict[str, float]] = {}
    for n in names:
        lo, hi = ranges[n]
        effects[n] = {get_extension(n).main_parameter: float(rng.uniform(lo, hi))}
    factory = effects_factory(effects) if effects else None
    if ideal:
        grid = {
            "payload": tuple(sorted(rng.choice([300.0, 600.0, 1000.0], 2, replace=False))),
            "trolley": tuple(sorted(rng.choice([15.0, 20.0, 25.0, 30.0, 35.0], 3,
                                               replace=False))),
            "rope": tuple(sorted(rng.choice([8.0, 10.0, 12.0], 2, replace=False))),
        }  # fmt: skip
        opts = {"n_experiments": 6, "duration": 20.0,
                "excitations": ("emergency_stop", "free_decay", "maneuver"),
                "slewing_speed": 0.04, **kw}  # fmt: skip
        vc = make_campaign(out_dir, seed=seed, grid=grid, model_factory=factory, ideal=True,
                           **opts)  # fmt: skip
        return vc, effects
    kw = dict(kw)
    n = kw.pop("n_experiments", None) or 24
    exc = kw.pop("excitations", FIELD_EXCITATIONS)
    sheet = load_parameters(kw["crane_path"]) if kw.get("crane_path") else load_parameters()
    plan = kw.pop("plan", None) or field_plan(sheet, rng, n, exc, kw.get("hook_mass"))
    opts = {"duration": FIELD_DURATION, **kw}
    vc = make_campaign(out_dir, seed=seed, plan=plan, model_factory=factory, **opts)
    return vc, effects


__all__ = [
    "VirtualCampaign", "make_campaign", "true_modes", "damping_ratios", "apply_damping",
    "operating_grid", "checked_plan", "grid_pairs", "field_plan", "true_structure_draw",
    "simulate_experiment", "record_columns", "relative_equilibrium", "default_factory",
    "drop_rows", "DEFAULT_GRID", "hidden_effect_campaign", "HIDDEN_RANGES",
    "IDEAL_HIDDEN_RANGES", "FIELD_EXCITATIONS", "FIELD_SWEEPS", "FIELD_DURATION",
    "STIFFNESS_SPREAD", "MISALIGNMENT", "DEFAULT_NOISE", "DEFAULT_BIAS", "ModelFactory",
    "Plan", "SimulatedRun", "STRUCTURAL_KINDS", "noise_spec",
]  # fmt: skip
