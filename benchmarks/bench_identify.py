"""Benchmark of ``crane-env identify``: write and diagnose a realistic virtual campaign.

Run: ``python -m benchmarks.bench_identify [N]`` from a source checkout; prints one
JSON object (see README, "Benchmarks"): seconds to write an ``N``-experiment
realistic virtual campaign (default 24: the field plan of
:func:`crane_env.sysid.virtual.hidden_effect_campaign`, 50 s records, noise and
bias on every column, stiffnesses off the data sheet by up to 20 %) with a
slewing-gear spring hidden, seconds to diagnose it from its files alone, the
verdict, the effects named and the recovered gear stiffness against the true one.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from crane_env.sysid.diagnosis import identify
from crane_env.sysid.virtual import hidden_effect_campaign


def bench_identify(n_experiments: int = 24, seed: int = 0) -> dict:
    """Seconds to write and to diagnose an ``n_experiments`` realistic campaign."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        vc, hidden = hidden_effect_campaign(Path(tmp) / "c", seed, ("slewing_compliance",),
                                            n_experiments=n_experiments)  # fmt: skip
        t1 = time.perf_counter()
        res = identify(vc.path)
        t2 = time.perf_counter()
    found = {f["effect"]: f["parameters"] for f in res.report["findings"]}
    c_slew = found.get("slewing_compliance", {}).get("c_slew", {}).get("value")
    return {"n_experiments": n_experiments, "campaign_seconds": t1 - t0,
            "identify_seconds": t2 - t1, "verdict": res.report["verdict"],
            "findings": sorted(found), "c_slew": c_slew,
            "c_slew_true": hidden["slewing_compliance"]["c_slew"]}  # fmt: skip


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    print(json.dumps(bench_identify(n), indent=2))
