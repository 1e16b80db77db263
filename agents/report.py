"""Tables, paired comparisons and figures of an evaluation (:mod:`agents.evaluate`).

:class:`EpisodeTally` sums an episode up step by step into its
:class:`EpisodeResult`; per policy and randomisation range, :func:`summarize`
reduces the episodes' results to the evaluation's JSON record (means, worst
cases, success rate, the drive-limit bound of :mod:`agents.bounds` and the
transport time relative to it), :func:`markdown_table` prints the records,
:func:`paired_comparison` and :func:`comparison_table` give the
episode-by-episode differences against a reference policy (the policies ran
the same seeded episodes), :func:`plots` draws trajectories, sway envelopes and
the residual sway per policy.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.bounds import time_over_bound

#: Randomisation ranges evaluated by default, in evaluation order.
RANGES = ("train", "held_out")
#: Every range an evaluation accepts, in report order: the default ones, then the field
#: ranges (per-episode model extensions, load-cell bias, sensor noise; crane_env.envs.field).
ALL_RANGES = RANGES + ("field", "field_train")


@dataclass
class EpisodeResult:
    """Metrics of one episode (SI units)."""

    seed: int
    success: bool
    transport_time_s: float
    residual_sway_m: float
    peak_sway_m: float
    jib_tip_rms_m: float
    drive_effort: float
    steps: int
    trace: dict = field(default_factory=dict, repr=False)
    episode_return: float = 0.0  # sum of the env's rewards
    #: [s] fastest move of the slowest drive (:func:`agents.bounds.drive_limit_bound`);
    #: None without a transport (sway damping)
    drive_limit_bound_s: float | None = None
    #: transport time / drive-limit bound; None without a bound or with a zero one
    time_over_bound: float | None = None


class EpisodeTally:
    """Running figures of one episode, step by step, and its :class:`EpisodeResult`.

    Both routes of :func:`agents.evaluate.evaluate` feed it the same numbers in the same order,
    so their results agree bit for bit.
    """

    def __init__(
        self,
        seed: int,
        control_period: float,
        keep_trace: bool = False,
        bound_s: float | None = None,
    ) -> None:
        self.seed = seed
        self.dt = control_period
        self.keep_trace = keep_trace
        self.bound = bound_s  # [s] the episode's drive-limit bound (None: no transport)
        self.peak, self.jib2, self.effort, self.total_reward = 0.0, 0.0, 0.0, 0.0
        self.n = 0
        self.trace = {"t": [], "sway": [], "distance": []} if keep_trace else {}

    def step(self, action: np.ndarray, reward: float, sway: float, info: dict) -> None:
        """One control period: the clipped ``action`` applied, the env's ``reward`` and
        ``info``, the payload ``sway`` [m] after it."""
        self.total_reward += float(reward)
        self.n += 1
        self.peak = max(self.peak, sway)
        self.jib2 += float(info.get("jib_tip_deflection_m", 0.0)) ** 2
        self.effort += float(action @ action) / 3.0
        if self.keep_trace:
            self.trace["t"].append(self.n * self.dt)
            self.trace["sway"].append(sway)
            self.trace["distance"].append(float(info.get("distance_m", 0.0)))

    def result(self, success: bool, hold_time: float, residual: float) -> EpisodeResult:
        """The episode's record; ``residual``: its residual sway [m]."""
        n, dt = self.n, self.dt
        # arrival: the step at which the final hold window began (it ends with the termination)
        t_transport = n * dt - (hold_time - dt if success else 0.0)
        return EpisodeResult(
            seed=self.seed,
            success=success,
            transport_time_s=t_transport,
            residual_sway_m=residual,
            peak_sway_m=self.peak,
            jib_tip_rms_m=math.sqrt(self.jib2 / max(n, 1)),
            drive_effort=self.effort / max(n, 1),
            steps=n,
            trace=self.trace,
            episode_return=self.total_reward,
            drive_limit_bound_s=self.bound,
            time_over_bound=time_over_bound(t_transport, self.bound),
        )


def summarize(policy: str, rng_name: str, results: list[EpisodeResult]) -> dict:
    """The JSON record (means, worst cases, success rate) of one policy on one range.

    ``drive_limit_bound_s`` is the mean bound of the episodes (None without a
    transport), ``time_over_bound`` and ``time_over_bound_worst`` the mean and
    largest ratio over the episodes that have one (a zero bound has none);
    None where no episode has one.
    """

    def arr(k):
        return np.array([getattr(r, k) for r in results], dtype=float)

    def known(k):  # the episodes' values that exist (None: no bound, or no ratio)
        return np.array([v for r in results if (v := getattr(r, k)) is not None], dtype=float)

    bounds, ratios = known("drive_limit_bound_s"), known("time_over_bound")

    out = {
        "policy": policy,
        "range": rng_name,
        "episodes": len(results),
        "transport_time_s": float(arr("transport_time_s").mean()),
        "transport_time_s_worst": float(arr("transport_time_s").max()),
        "residual_sway_m": float(arr("residual_sway_m").mean()),
        "residual_sway_m_worst": float(arr("residual_sway_m").max()),
        "peak_sway_m": float(arr("peak_sway_m").mean()),
        "peak_sway_m_worst": float(arr("peak_sway_m").max()),
        "jib_tip_rms_m": float(arr("jib_tip_rms_m").mean()),
        "jib_tip_rms_m_worst": float(arr("jib_tip_rms_m").max()),
        "drive_effort": float(arr("drive_effort").mean()),
        "success_rate": float(np.mean([r.success for r in results])),
        "episode_return": float(arr("episode_return").mean()),
        "drive_limit_bound_s": float(bounds.mean()) if len(bounds) else None,
        "time_over_bound": float(ratios.mean()) if len(ratios) else None,
        "time_over_bound_worst": float(ratios.max()) if len(ratios) else None,
    }
    for k, v in out.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"non-finite {k} for {policy} on {rng_name}")
    return out


def paired_comparison(traces: dict, reference: str) -> list[dict]:
    """Per policy and range, episode-by-episode differences against ``reference``.

    The policies ran the same seeded episodes, so differences are paired:
    residual sway [m] and transport time [s] of the policy minus the
    reference's, as mean, standard error of the mean, worst (largest) and the
    number of episodes in which the policy left less residual sway.
    """
    out = []
    names = list(dict.fromkeys(k[0] for k in traces if k[0] != reference))  # evaluation order
    if not any(k[0] == reference for k in traces):
        raise ValueError(f"--compare: {reference!r} is not among the evaluated policies")
    for rng_name in ALL_RANGES:
        ref = traces.get((reference, rng_name))
        if ref is None:
            continue
        for name in names:
            res = traces[(name, rng_name)]
            pairs = list(zip(res, ref, strict=True))  # the same seeds, in order
            ds = np.array([a.residual_sway_m - b.residual_sway_m for a, b in pairs])
            dt = np.array([a.transport_time_s - b.transport_time_s for a, b in pairs])
            n = len(ds)
            out.append({
                "policy": name, "reference": reference, "range": rng_name, "episodes": n,
                "d_residual_sway_m": float(ds.mean()), "d_residual_sway_m_se": _sem(ds),
                "d_residual_sway_m_worst": float(ds.max()),
                "less_sway_episodes": int((ds < 0).sum()),
                "d_transport_time_s": float(dt.mean()), "d_transport_time_s_se": _sem(dt),
                "d_transport_time_s_worst": float(dt.max()),
            })  # fmt: skip
    return out


def _sem(d: np.ndarray) -> float:
    """Standard error of the mean (0 for a single value)."""
    return float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else 0.0


def comparison_table(rows: list[dict]) -> str:
    """Markdown table of :func:`paired_comparison` (differences policy - reference)."""
    if not rows:
        return ""
    ref = rows[0]["reference"]
    lines = [
        f"Paired against {ref} (policy - {ref}, same episodes; mean +- standard error, worst):",
        "",
        "| policy | range | residual sway [mm] | worst [mm] | less sway in | "
        "transport time [s] | worst [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['policy']} | {r['range']} "
            f"| {1e3 * r['d_residual_sway_m']:+.1f} +- {1e3 * r['d_residual_sway_m_se']:.1f} "
            f"| {1e3 * r['d_residual_sway_m_worst']:+.1f} "
            f"| {r['less_sway_episodes']} / {r['episodes']} "
            f"| {r['d_transport_time_s']:+.2f} +- {r['d_transport_time_s_se']:.2f} "
            f"| {r['d_transport_time_s_worst']:+.1f} |"
        )
    return "\n".join(lines)


def markdown_table(records: list[dict]) -> str:
    """The evaluation table (mean / worst; "-": no drive-limit bound or no ratio)."""
    head = (
        "| policy | range | success | transport time [s] | bound [s] | time / bound "
        "| residual sway [m] | peak sway [m] | jib tip RMS [mm] | effort |"
    )
    rows = [head, "|---|---|---|---|---|---|---|---|---|---|"]
    for r in records:
        bound, ratio = r.get("drive_limit_bound_s"), r.get("time_over_bound")
        worst = r.get("time_over_bound_worst")
        rows.append(
            f"| {r['policy']} | {r['range']} | {r['success_rate']:.0%} "
            f"| {r['transport_time_s']:.1f} / {r['transport_time_s_worst']:.1f} "
            f"| {'-' if bound is None else f'{bound:.1f}'} "
            f"| {'-' if ratio is None else f'{ratio:.2f} / {worst:.2f}'} "
            f"| {r['residual_sway_m']:.3f} / {r['residual_sway_m_worst']:.3f} "
            f"| {r['peak_sway_m']:.2f} / {r['peak_sway_m_worst']:.2f} "
            f"| {1e3 * r['jib_tip_rms_m']:.1f} / {1e3 * r['jib_tip_rms_m_worst']:.1f} "
            f"| {r['drive_effort']:.3f} |"
        )
    return "\n".join(rows) + (
        "\n\nmean / worst over the episodes of each range; bound: the drive-limit bound "
        "(mean), time / bound over the episodes with a non-zero bound."
    )


def plots(traces: dict, records: list[dict], folder: str | os.PathLike) -> list[Path]:
    """Trajectory, sway-envelope and bar-chart figures (PNG) into ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for rng_name in ALL_RANGES:
        items = [(k[0], v) for k, v in traces.items() if k[1] == rng_name]
        if not items:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for name, res in items:
            tr = res[0].trace
            if tr:
                ax1.plot(tr["t"], tr["distance"], label=name)
                ax2.plot(tr["t"], tr["sway"], label=name)
        ax1.set_ylabel("distance to target [m]")
        ax2.set_ylabel("payload sway [m]")
        ax2.set_xlabel("t [s]")
        ax1.legend(fontsize=7)
        fig.suptitle(f"first episode, {rng_name} range")
        p = folder / f"trajectories_{rng_name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(p)
        fig, ax = plt.subplots(figsize=(8, 4))
        for name, res in items:
            ax.plot(sorted(r.peak_sway_m for r in res), marker="o", label=name)
        ax.set_ylabel("peak sway per episode (sorted) [m]")
        ax.set_xlabel("episode rank")
        ax.legend(fontsize=7)
        p = folder / f"sway_envelope_{rng_name}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        written.append(p)
    fig, ax = plt.subplots(figsize=(9, 4))
    names = sorted({r["policy"] for r in records})
    # the default ranges always (as bars of zero if not evaluated), the field ones if evaluated
    ranges = list(RANGES) + [r for r in ALL_RANGES[len(RANGES):]
                             if any(rec["range"] == r for rec in records)]  # fmt: skip
    width = 0.8 / max(len(ranges), 1)
    for k, rng_name in enumerate(ranges):
        vals = [
            next(
                (
                    r["residual_sway_m"]
                    for r in records
                    if r["policy"] == n and r["range"] == rng_name
                ),
                0.0,
            )
            for n in names
        ]
        ax.bar(np.arange(len(names)) + k * width, vals, width, label=rng_name)
    ticks = np.arange(len(names)) + width * (len(ranges) - 1) / 2
    ax.set_xticks(ticks, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("mean residual sway [m]")
    ax.legend()
    fig.tight_layout()
    p = folder / "residual_sway.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    written.append(p)
    return written
