"""Seed survey of ``crane-env identify`` on campaigns with hidden model extensions.

For every case (an extension hidden alone, ``none`` for no hidden effect, or several
joined by ``+``) and every seed, :func:`crane_env.sysid.virtual.hidden_effect_campaign`
draws the effect's magnitude and the operating grid from the seed, the campaign is
diagnosed from its files alone (:func:`crane_env.sysid.diagnosis.identify`), and the result
is checked against the acceptance test
(:func:`crane_env.sysid.diagnosis.diagnosis_failures`: the hidden effects named, the main
parameter within 20 %, a positive held-out gain; ``none`` for no hidden effect).

The survey runs on the ideal campaigns (``ideal=True``); ``--realistic`` runs it on
the realistic field-sized ones (:func:`hidden_effect_campaign`'s default, the table of
``docs/measured-data.md``), with the decoys of :mod:`crane_env.sysid.decoys` among the
cases (``decoy:KIND``: the verdict must be ``unexplained`` with no cause named).

Run (serially, one diagnosis at a time; 10-40 s each on the 2-core machine)::

    python benchmarks/identify_seeds.py --seeds 1-10 --out benchmarks/identify_seeds
    python benchmarks/identify_seeds.py --cases slewing_compliance,none --seeds 3,7

Writes ``OUT.json`` (one row per case and seed) and ``OUT.md`` (success per case,
then every row), both atomically after every diagnosis; ``--resume`` keeps the rows
already in ``OUT.json`` and runs only the missing ones.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from crane_env.model.extensions import available_extensions, get_extension
from crane_env.sysid.decoys import DECOY_KINDS, decoy_campaign
from crane_env.sysid.diagnosis import diagnosis_failures, identify
from crane_env.sysid.virtual import hidden_effect_campaign
from crane_env.util.atomic import atomic_write_text

TWO = "structural_damping+pendulum_damping"
DEFAULT_CASES = [*available_extensions(), "none", TWO]
#: Cases of cranes with physics outside the library (realistic campaigns only).
DECOY_CASES = [f"decoy:{k}" for k in DECOY_KINDS]


def case_names(case: str) -> tuple[str, ...]:
    """``"none"`` -> (), ``"a+b"`` -> ("a", "b"); a decoy hides no extension."""
    if case == "none" or case.startswith("decoy:"):
        return ()
    return tuple(case.split("+"))


def decoy_failures(report: dict) -> list[str]:
    """A decoy must end ``unexplained`` with no cause named."""
    named = [f["effect"] for f in report["findings"]]
    if report["verdict"] == "unexplained" and not named:
        return []
    return [f"verdict {report['verdict']} naming {named} (want unexplained, none named)"]


def run_case(case: str, seed: int, ideal: bool = True, n_experiments: int | None = None
             ) -> dict:  # fmt: skip
    """Build the campaign of ``case`` and ``seed``, diagnose it, check it (one table row)."""
    names = case_names(case)
    kw = {} if n_experiments is None else {"n_experiments": n_experiments}
    with tempfile.TemporaryDirectory(prefix="idseed-") as tmp:
        t0 = time.perf_counter()
        if case.startswith("decoy:"):
            vc, _ = decoy_campaign(Path(tmp) / "c", seed, case.split(":", 1)[1], **kw)
            effects = {}
        else:
            vc, effects = hidden_effect_campaign(Path(tmp) / "c", seed, names, ideal=ideal,
                                                 **kw)  # fmt: skip
        t1 = time.perf_counter()
        res = identify(vc.path)
        t2 = time.perf_counter()
    rep = res.report
    found = {f["effect"]: f for f in rep["findings"]}
    cands = rep["base"]["candidates"]
    per = {}
    for n, vals in effects.items():
        p = get_extension(n).main_parameter
        true = vals[p]
        d = {"parameter": p, "true": true}
        if n in found:
            est = found[n]["parameters"][p]["value"]
            d.update(estimate=est, ratio=est / true, gain=found[n]["held_out"]["relative_gain"])
        # the hidden effect's first candidate fit (on top of the base or of what was found)
        c = [c for c in cands if c["effect"] == n and c.get("applicable")]
        if c:
            c0 = c[-1]
            d["candidate"] = {
                "on_top_of": c0["on_top_of"], "value": c0["values"][p],
                "delta_bic": c0["delta_bic"],
                "gain": None if c0["held_out"] is None else c0["held_out"]["relative_gain"],
                "significant": c0["significant"], "reason": c0.get("reason"),
            }  # fmt: skip
        per[n] = d
    fails = decoy_failures(rep) if case.startswith("decoy:") else diagnosis_failures(rep,
                                                                                      effects)
    ho = rep["base"]["held_out"]
    return {
        "case": case, "seed": seed, "ok": not fails, "failures": fails,
        "verdict": rep["verdict"], "named": [f["effect"] for f in rep["findings"]],
        "effects": per, "held_out_chi2": ho["chi2"], "chi2_limit": ho["chi2_limit"],
        "final_chi2": ho["final_chi2"],
        "grid": sorted({(e.modal_operating_point().payload_mass, float(e.column("x_tr")[0]))
                        for e in vc.campaign.experiments}),
        "campaign_seconds": t1 - t0, "identify_seconds": t2 - t1,
    }  # fmt: skip


def _fmt(v: float | None, spec: str = ".3g") -> str:
    return "-" if v is None else format(v, spec)


def markdown(rows: list[dict], cases: list[str]) -> str:
    """Success per case, then one line per diagnosis."""
    L = ["# identify seed survey", "",
         "Acceptance: hidden effects named, main parameter within 20 %, positive "
         "held-out gain; `none` with no hidden effect. Made by `benchmarks/identify_seeds.py`.",
         "", "| case | passed | main parameter error (median / max) | failing seeds "
         "| mean identify time [s] |", "|---|---|---|---|---|"]  # fmt: skip
    for case in cases:
        rs = sorted((r for r in rows if r["case"] == case), key=lambda r: r["seed"])
        if not rs:
            continue
        bad = [str(r["seed"]) for r in rs if not r["ok"]]
        t = sum(r["identify_seconds"] for r in rs) / len(rs)
        L.append(f"| {case} | {sum(r['ok'] for r in rs)}/{len(rs)} | {parameter_error(rs)} "
                 f"| {', '.join(bad) or '-'} | {t:.0f} |")  # fmt: skip
    L += ["", "| case | seed | ok | verdict | named | estimate / true | held-out gain | "
          "failures |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in sorted(rows, key=lambda r: (cases.index(r["case"]) if r["case"] in cases
                                         else len(cases), r["seed"])):  # fmt: skip
        ratios = ", ".join(f"{_fmt(d.get('ratio'), '.2f')}" for d in r["effects"].values())
        gains = ", ".join(f"{_fmt(d.get('gain'), '.2f')}" for d in r["effects"].values())
        L.append(f"| {r['case']} | {r['seed']} | {'yes' if r['ok'] else 'NO'} | "
                 f"{r['verdict']} | {', '.join(r['named']) or '-'} | {ratios or '-'} | "
                 f"{gains or '-'} | {'; '.join(r['failures']) or '-'} |")  # fmt: skip
    return "\n".join(L) + "\n"


def parameter_error(rows: list[dict]) -> str:
    """Median and largest ``|estimate / true - 1|`` of the hidden effects' main parameters
    over ``rows``, in per cent, and how many were found ("-": nothing hidden)."""
    ratios = [d["ratio"] for r in rows for d in r["effects"].values() if "ratio" in d]
    n = sum(len(r["effects"]) for r in rows)
    if n == 0:
        return "-"
    if not ratios:
        return f"not found (0 of {n})"
    err = sorted(100.0 * abs(x - 1.0) for x in ratios)
    med = float(np.median(err))
    return f"{med:.1f} / {err[-1]:.1f} % ({len(err)} of {n} found)"


def parse_seeds(text: str) -> list[int]:
    """``"1-10"``, ``"1,4,7"`` or a mix."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=None,
                    help="comma-separated: extension names, 'none', or 'a+b' (default: "
                    "every extension, none, " + TWO + ")")  # fmt: skip
    ap.add_argument("--seeds", default="1-10", help="e.g. 1-10 or 1,3,5 (default 1-10)")
    ap.add_argument("--out", default="identify_seeds", metavar="STEM",
                    help="writes STEM.json and STEM.md (default ./identify_seeds)")
    ap.add_argument("--resume", action="store_true", help="keep the rows already in STEM.json")
    ap.add_argument("--realistic", action="store_true",
                    help="realistic field-sized campaigns instead of the ideal ones (the "
                    "default cases then include the decoys)")  # fmt: skip
    ap.add_argument("--n-experiments", type=int, default=None,
                    help="experiments per realistic campaign (default 24)")
    args = ap.parse_args(argv)
    default = DEFAULT_CASES + (DECOY_CASES if args.realistic else [])
    cases = [c.strip() for c in (args.cases or ",".join(default)).split(",") if c.strip()]
    for c in cases:
        if c.startswith("decoy:") and c not in DECOY_CASES:
            ap.error(f"unknown decoy {c!r}; known: {DECOY_CASES}")
        for n in case_names(c):
            get_extension(n)
    seeds = parse_seeds(args.seeds)
    stem = Path(args.out)
    jpath, mpath = stem.with_suffix(".json"), stem.with_suffix(".md")
    rows: list[dict] = []
    if args.resume and jpath.exists():
        rows = json.loads(jpath.read_text())["rows"]
    done = {(r["case"], r["seed"]) for r in rows}
    all_cases = list(dict.fromkeys([*cases, *(r["case"] for r in rows)]))
    for case in cases:
        for seed in seeds:
            if (case, seed) in done:
                continue
            r = run_case(case, seed, ideal=not args.realistic, n_experiments=args.n_experiments)
            rows.append(r)
            print(f"{case:40s} seed {seed:3d}: {'ok ' if r['ok'] else 'FAIL'} {r['verdict']:11s}"
                  f" {','.join(r['named']) or '-':30s} {r['identify_seconds']:5.1f} s  "
                  f"{'; '.join(r['failures'])}", flush=True)  # fmt: skip
            atomic_write_text(jpath, json.dumps({"rows": rows}, indent=1) + "\n")
            atomic_write_text(mpath, markdown(rows, all_cases))
    bad = [r for r in rows if r["case"] in cases and r["seed"] in seeds and not r["ok"]]
    print(f"{len(bad)} failing of {sum(r['case'] in cases and r['seed'] in seeds for r in rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
