"""``crane-env campaign``: write a virtual measurement campaign (:mod:`crane_env.sysid.virtual`).

Realistic by default: the built crane's stiffnesses off its data sheet, misaligned IMUs,
noise and bias on every measured column, quantised encoders, the logger's anti-alias
filter. ``--ideal``: the data sheet's structure and an ideal logger (unit tests).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from crane_env.sysid.campaign import EXCITATIONS
from crane_env.sysid.virtual import make_campaign


def parse_damping(text: str | None):
    """``"0.02"`` or ``"structural=0.02,pendulum=0.005"`` -> float or dict."""
    if text is None:
        return None
    try:
        return float(text)
    except ValueError:
        pass
    out = {}
    for part in text.split(","):
        k, sep, v = part.partition("=")
        if not sep:
            raise ValueError(f"--damping: expected ZETA or KIND=ZETA[,KIND=ZETA], got {text!r}")
        out[k.strip()] = float(v)
    return out


def parse_floats(text: str) -> tuple[float, ...]:
    from crane_env.modal.sweeps import parse_range

    return tuple(float(v) for v in parse_range(text))


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``campaign`` subcommand (virtual instrumented crane) to argparse subparsers."""
    p = subparsers.add_parser(
        "campaign",
        help="write a virtual measurement campaign",
        description="Simulate a measurement campaign of the virtual instrumented crane. "
        "By default the campaign is realistic: every stiffness the eq. (54) calibration fits is "
        "drawn within +-20 % of the data sheet from the seed, each IMU is misaligned by a few "
        "tenths of a degree, every measured column (IMUs, rope angle, encoders, drive speeds) "
        "carries white noise and a per-experiment bias, the encoders are quantised, and the "
        "IMU and rope-angle channels pass a 4th-order Butterworth anti-alias low-pass at "
        "0.4 x the sample rate before sampling; the commanded accelerations are exact. The "
        "truth is not written into the campaign. --ideal: the data sheet's structure, exact "
        "drive columns, IMU axes along the structure's, no filter (IMU and rope-angle noise "
        "and bias only).",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="campaign directory to write")
    p.add_argument("--crane", metavar="PATH", help="crane data sheet (default: embedded)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--n-experiments",
        type=int,
        default=None,
        metavar="N",
        help="draw N (point, excitation) pairs (default: all combinations)",
    )
    p.add_argument("--payload", default=None, metavar="KG", help="payloads: START:STOP:N or value")
    p.add_argument("--trolley", default=None, metavar="M", help="trolley positions")
    p.add_argument("--rope", default=None, metavar="M", help="rope lengths")
    p.add_argument("--sling", default=None, metavar="M", help="sling lengths")
    p.add_argument(
        "--excitations",
        default=",".join(EXCITATIONS),
        help="comma-separated subset of " + ", ".join(EXCITATIONS),
    )
    p.add_argument(
        "--noise",
        type=float,
        default=1.0,
        metavar="K",
        help="factor on the default noise and bias of every measured column (0: none; "
        "the realistic structure, quantisation and filter stay)",
    )
    p.add_argument(
        "--ideal",
        action="store_true",
        help="ideal crane and logger: data-sheet stiffnesses, exact encoders and drive "
        "speeds, aligned IMUs, no anti-alias filter (default: realistic)",
    )
    p.add_argument(
        "--damping",
        default=None,
        metavar="SPEC",
        help="modal damping: ZETA or KIND=ZETA,... (kinds, 'structural', 'pendulum')",
    )
    p.add_argument("--duration", type=float, default=20.0, metavar="S", help="record length [s]")
    p.add_argument("--sample-rate", type=float, default=50.0, metavar="HZ")
    p.add_argument("--gaps", type=int, default=0, help="gaps (missing rows) per experiment")
    p.add_argument(
        "--effect",
        action="append",
        default=[],
        metavar="NAME[:P=V,...]",
        help="hidden model extension (repeatable), e.g. rope_elasticity:ea_per_fall=2e6; "
        "names and parameters in crane_env.model.extensions",
    )
    p.set_defaults(func=run)  # fmt: skip
    return p


def parse_effects(specs: Sequence[str]) -> dict[str, dict[str, float]]:
    """``["name:p=v,q=w", "other"]`` -> ``{"name": {"p": v, "q": w}, "other": {}}``."""
    out: dict[str, dict[str, float]] = {}
    for spec in specs:
        name, _, rest = spec.partition(":")
        vals = {}
        for item in filter(None, (s.strip() for s in rest.split(","))):
            k, eq, v = item.partition("=")
            if not eq:
                raise ValueError(f"--effect {spec!r}: expected PARAM=VALUE, got {item!r}")
            vals[k.strip()] = float(v)
        out[name.strip()] = vals
    return out


def run(args: argparse.Namespace) -> int:
    """Handler of ``crane-env campaign``: write the campaign, print a one-line summary."""
    factory = None
    effects = parse_effects(getattr(args, "effect", []) or [])
    if effects:
        from crane_env.model.extensions import model_factory

        factory = model_factory(effects)
    grid = {}
    for key in ("payload", "trolley", "rope", "sling"):
        v = getattr(args, key, None)
        if v is not None:
            grid[key] = parse_floats(v)
    exc = tuple(e.strip() for e in args.excitations.split(",") if e.strip())
    vc = make_campaign(
        args.out,
        crane_path=args.crane,
        seed=args.seed,
        grid=grid,
        excitations=exc,
        n_experiments=args.n_experiments,
        noise=args.noise,
        bias=args.noise,
        duration=args.duration,
        sample_rate=args.sample_rate,
        damping=parse_damping(args.damping),
        gaps=args.gaps,
        model_factory=factory,
        ideal=bool(getattr(args, "ideal", False)),
    )
    print(f"wrote {len(vc.campaign.experiments)} experiments to {vc.path}")
    return 0
