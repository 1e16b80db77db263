"""``crane-env identify``: diagnose a measurement campaign (:mod:`crane_env.sysid.diagnosis`)."""

from __future__ import annotations

import argparse
import sys

from crane_env.model.extensions import REGISTRY, available_extensions
from crane_env.sysid.campaign import read_campaign
from crane_env.sysid.diagnosis import identify
from crane_env.sysid.report import write_outputs


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``identify`` subcommand to argparse subparsers."""
    p = subparsers.add_parser(
        "identify", help="diagnose a measurement campaign: what the model misses, and why"
    )
    p.add_argument("campaign", metavar="CAMPAIGN_DIR", help="campaign directory")
    p.add_argument("--json", default=None, metavar="PATH", help="write report.json here")
    p.add_argument("--report", default=None, metavar="PATH", help="write the Markdown note")
    p.add_argument("--plots", default=None, metavar="DIR", help="write the figures here")
    p.add_argument("--extensions", default=None, metavar="LIST",
                   help="comma-separated extensions to try (default: all available: "
                   + ", ".join(available_extensions()) + ")")  # fmt: skip
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="fan the experiments out as Ray tasks on a cluster: auto, "
                   "ray://host:10001, or local (pip install 'crane-env[ray]')")  # fmt: skip
    p.add_argument("-j", "--workers", type=int, default=1, metavar="N",
                   help="processes for the experiments and the extension fits on this "
                   "machine (default 1; the report is the same)")  # fmt: skip
    p.add_argument("--max-retries", type=int, default=2,
                   help="retries of a failed Ray task before the diagnosis fails")
    p.add_argument("--flag-outliers", action="store_true",
                   help="read past values beyond the plausibility limits and the data sheet "
                   "(samples dropped, operating points kept) and name each one in the report "
                   "instead of stopping (docs/measurements.md)")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bars (drawn on standard error only when it is a terminal)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Handler of ``crane-env identify``: diagnose, write outputs, print the verdict."""
    ext = None
    if args.extensions:
        ext = [e.strip() for e in args.extensions.split(",") if e.strip()]
        for e in ext:
            if e not in REGISTRY:
                raise ValueError(f"--extensions: unknown {e!r}; known: {sorted(REGISTRY)}")
            if not REGISTRY[e].available:
                raise ValueError(
                    f"--extensions: {e!r} is not yet available (needs extra "
                    "degrees of freedom in the derivation)"
                )
    if getattr(args, "workers", 1) < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if getattr(args, "max_retries", 2) < 0:
        raise ValueError(f"--max-retries must be >= 0, got {args.max_retries}")
    from crane_env.util.raytools import RayTaskFailed

    campaign, flags = args.campaign, []
    if getattr(args, "flag_outliers", False):
        campaign = read_campaign(args.campaign, outliers="flag")
        flags = campaign.flags
        for f in flags:
            print(f"crane-env identify: outlier flagged: {f}", file=sys.stderr)
    try:
        res = identify(campaign, ext, ray_address=getattr(args, "ray", None),
                       max_retries=getattr(args, "max_retries", 2),
                       quiet=getattr(args, "quiet", False),
                       workers=getattr(args, "workers", 1))  # fmt: skip
    except ImportError as exc:  # --ray without the extra: the install hint
        print(f"crane-env identify: error: {exc}", file=sys.stderr)
        return 2
    except RayTaskFailed as exc:
        print(f"crane-env identify: error: {exc}", file=sys.stderr)
        return 1
    notes = res.report["base"]["notes"]
    notes[:0] = [f"outlier flagged: {f}" for f in flags]  # named in report.json and the note
    write_outputs(res, args.json, args.report, args.plots)
    names = ", ".join(f["effect"] for f in res.report["findings"]) or "-"
    print(f"verdict: {res.report['verdict']}; findings: {names} ({res.seconds:.1f} s)")
    return 0
