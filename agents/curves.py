"""Learning curves of training runs: success rate, final sway and return against steps.

Every run of ``train.py`` keeps the history of its periodic evaluations on the
same validation episodes (:func:`agents.train.same_episodes_eval_callback`):
``eval/evaluations.npz`` (returns, lengths, ``is_success``) and
``eval/sway.npz`` (the payload sway amplitude at each episode's last step [m]).
This module reads those of several runs, groups them (for instance one
algorithm's seeds) and draws one figure with three panels against training
steps, plus a table of every run's last and best evaluation::

    python -m agents.curves --group PPO logs/scratch/ppo/CraneTransport-v0_{0,1,2} \\
        --group SAC logs/scratch/sac/CraneTransport-v0_{0,1,2} --out docs/evaluation/scratch

writes ``scratch.png``, ``scratch.md`` and ``scratch.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crane_env.util.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["Curve", "build_parser", "main", "read_curve", "summary", "write_figure"]


@dataclass(frozen=True)
class Curve:
    """One run's evaluation history (one row per evaluation)."""

    run: Path
    steps: np.ndarray  # (n,) training steps at each evaluation
    success: np.ndarray  # (n,) share of the evaluation episodes that arrived
    sway: np.ndarray  # (n,) mean payload sway at the episodes' last step [m]
    ret: np.ndarray  # (n,) mean episode return
    episodes: int  # evaluation episodes per evaluation


def read_curve(run: str | Path) -> Curve:
    """Read a run folder's evaluation history.

    Raises
    ------
    FileNotFoundError
        No ``eval/evaluations.npz`` or ``eval/sway.npz`` in ``run``.
    ValueError
        The two files disagree on the evaluation steps, or a value is not finite.
    """
    run = Path(run)
    ev, sw = run / "eval" / "evaluations.npz", run / "eval" / "sway.npz"
    for f in (ev, sw):
        if not f.exists():
            raise FileNotFoundError(f"{f}: no evaluation history (a run of train.py writes it)")
    with np.load(ev) as h, np.load(sw) as s:
        steps = np.asarray(h["timesteps"], dtype=np.int64)
        results = np.asarray(h["results"], dtype=float)
        succ = np.asarray(h["successes"], dtype=float) if "successes" in h else None
        sway = np.asarray(s["sway"], dtype=float)
        if not np.array_equal(np.asarray(s["timesteps"], dtype=np.int64), steps):
            raise ValueError(f"{sw}: its evaluation steps differ from those of {ev}")
    if succ is None:
        raise ValueError(f"{ev}: no 'successes' (the env reports info['is_success'])")
    for name, a in (("results", results), ("successes", succ), ("sway", sway)):
        if a.shape[0] != steps.size or not np.all(np.isfinite(a)):
            raise ValueError(f"{run}: '{name}' has {a.shape[0]} rows for {steps.size} "
                             f"evaluations or non-finite values")  # fmt: skip
    return Curve(run, steps, succ.mean(axis=1), sway.mean(axis=1), results.mean(axis=1),
                 int(results.shape[1]))  # fmt: skip


def summary(groups: dict[str, list[Curve]]) -> list[dict]:
    """Per run: the last and the best evaluation (best: highest success, then lowest sway)."""
    rows = []
    for label, curves in groups.items():
        for c in curves:
            best = max(range(c.steps.size), key=lambda i: (c.success[i], -c.sway[i]))
            rows.append({
                "group": label, "run": c.run.name, "episodes": c.episodes,
                "steps": int(c.steps[-1]),
                "last_success": float(c.success[-1]), "last_sway_m": float(c.sway[-1]),
                "last_return": float(c.ret[-1]),
                "best_steps": int(c.steps[best]), "best_success": float(c.success[best]),
                "best_sway_m": float(c.sway[best]),
            })  # fmt: skip
    return rows


def markdown(rows: list[dict]) -> str:
    """The table of :func:`summary` in Markdown."""
    lines = [
        "| group | run | steps | success (last) | sway at end [mm] (last) | return (last) "
        "| best at | success (best) | sway [mm] (best) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['group']} | {r['run']} | {r['steps']:,} | {r['last_success']:.2f} "
            f"| {1e3 * r['last_sway_m']:.0f} | {r['last_return']:.1f} | {r['best_steps']:,} "
            f"| {r['best_success']:.2f} | {1e3 * r['best_sway_m']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def write_figure(groups: dict[str, list[Curve]], path: str | Path) -> Path:
    """Three panels against training steps, one colour per group, one line per run."""
    import io

    from crane_env.modal.plots import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    panels = (("success", "success rate", 1.0), ("sway", "sway at episode end [mm]", 1e3),
              ("ret", "return", 1.0))  # fmt: skip
    for g, (label, curves) in enumerate(groups.items()):
        for k, c in enumerate(curves):
            for ax, (attr, _, scale) in zip(axes, panels, strict=True):
                ax.plot(c.steps, scale * getattr(c, attr), color=colours[g % len(colours)],
                        alpha=0.8, label=label if k == 0 else None)  # fmt: skip
    for ax, (_, title, _) in zip(axes, panels, strict=True):
        ax.set_xlabel("training steps")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def build_parser() -> argparse.ArgumentParser:
    """Command line of ``python -m agents.curves``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--group", nargs="+", action="append", required=True,
                    metavar=("LABEL", "RUN"),
                    help="a label and its run folders (repeat for several groups)")
    ap.add_argument("--out", type=Path, required=True,
                    help="output stem: <out>.png, <out>.md, <out>.json")  # fmt: skip
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; status 2 on a missing or malformed run folder."""
    args = build_parser().parse_args(argv)
    groups: dict[str, list[Curve]] = {}
    try:
        for label, *runs in args.group:
            if not runs:
                raise ValueError(f"--group {label}: no run folders")
            groups[label] = [read_curve(r) for r in runs]
    except (FileNotFoundError, ValueError) as exc:
        print(f"agents.curves: error: {exc}", file=sys.stderr)
        return 2
    rows = summary(groups)
    write_figure(groups, args.out.with_suffix(".png"))
    atomic_write_text(args.out.with_suffix(".md"), markdown(rows))
    atomic_write_text(args.out.with_suffix(".json"), json.dumps(rows, indent=2) + "\n")
    print(markdown(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
