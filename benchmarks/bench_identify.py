"""Benchmark of ``crane-env identify``: write and diagnose a realistic virtual campaign.

Run: ``python -m benchmarks.bench_identify [N] [--figure=PATH] [--workers=W]`` from a
source checkout (``--figure=PATH``: also the diagnosis' figure of the emergency stop with
the lightest payload, the README's figure; ``--workers=W``: processes of the diagnosis,
default every core); prints one
JSON object (see README, "Benchmarks"): seconds to write an ``N``-experiment
realistic virtual campaign (default 24: the field plan of
:func:`crane_env.sysid.virtual.hidden_effect_campaign`, 50 s records, noise and
bias on every column, stiffnesses off the data sheet by up to 20 %) with a
slewing-gear spring hidden, seconds to diagnose it from its files alone, the
verdict, the effects named and the recovered gear stiffness against the true one.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from crane_env.sysid.diagnosis import identify
from crane_env.sysid.virtual import hidden_effect_campaign


def bench_identify(n_experiments: int = 24, seed: int = 0, figure: str | None = None,
                   workers: int | None = None) -> dict:  # fmt: skip
    """Seconds to write and to diagnose an ``n_experiments`` realistic campaign.

    ``workers``: processes of the diagnosis (default: every core, ``os.cpu_count()``).

    ``figure``: write :func:`crane_env.sysid.figures.experiment_figure` of the emergency
    stop with the lightest payload there (PNG, atomic).
    """
    workers = int(workers or os.cpu_count() or 1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        vc, hidden = hidden_effect_campaign(Path(tmp) / "c", seed, ("slewing_compliance",),
                                            n_experiments=n_experiments)  # fmt: skip
        t1 = time.perf_counter()
        res = identify(vc.path, workers=workers)
        t2 = time.perf_counter()
        if figure is not None:
            write_figure(res, figure)
    found = {f["effect"]: f["parameters"] for f in res.report["findings"]}
    c_slew = found.get("slewing_compliance", {}).get("c_slew", {}).get("value")
    return {"n_experiments": n_experiments, "workers": workers, "campaign_seconds": t1 - t0,
            "identify_seconds": t2 - t1, "verdict": res.report["verdict"],
            "findings": sorted(found), "c_slew": c_slew,
            "c_slew_true": hidden["slewing_compliance"]["c_slew"]}  # fmt: skip


def write_figure(res, path: str) -> None:
    """The experiment figure of the lightest-payload emergency stop of ``res``."""
    import io

    from crane_env.modal.plots import pyplot
    from crane_env.sysid.figures import experiment_figure
    from crane_env.util.atomic import atomic_write_bytes

    exps = [e for e in res.diagnosis.campaign.experiments if e.excitation == "emergency_stop"]
    eid = min(exps, key=lambda e: (e.payload_mass, e.id)).id
    plt = pyplot()
    fig = experiment_figure(res, eid, plt)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=90, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    fig = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--figure=")), None)
    w = next((int(a.split("=", 1)[1]) for a in sys.argv[1:] if a.startswith("--workers=")),
             None)  # fmt: skip
    n = int(args[0]) if args else 24
    print(json.dumps(bench_identify(n, figure=fig, workers=w), indent=2))
