"""``crane-env bench``: the speed benchmarks of a source checkout.

The benchmarks live in the repository's ``benchmarks/`` folder, beside the
package, and are not installed with it: from a wheel the command fails with a
one-line error.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from types import ModuleType


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = subparsers.add_parser("bench", help="speed benchmarks against the straightforward route")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    p.add_argument("--train-steps", type=int, default=None, metavar="N",
                   help="transitions of each timed residual PPO run (default 2048, with "
                   "--quick 128; 0 skips them)")  # fmt: skip
    p.set_defaults(func=run)


def benchmarks_dir() -> Path:
    """The ``benchmarks/`` folder of the source checkout that holds this package."""
    import crane_env

    return Path(crane_env.__file__).resolve().parents[1] / "benchmarks"


def load_benchmarks(name: str = "bench_model") -> ModuleType:
    """Import ``benchmarks.<name>`` from the source checkout.

    Puts the checkout's root on ``sys.path`` if needed. Raises
    FileNotFoundError when the folder is absent (package installed from a
    wheel) or when another ``benchmarks`` package shadows it.
    """
    folder = benchmarks_dir()
    if not (folder / f"{name}.py").is_file():
        raise FileNotFoundError(
            f"{folder / (name + '.py')} not found: the benchmarks run from a source checkout "
            "(they are not installed with the package)"
        )
    root = str(folder.parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    module = importlib.import_module(f"benchmarks.{name}")
    if Path(module.__file__).resolve().parent != folder:
        raise FileNotFoundError(
            f"benchmarks.{name} was imported from {module.__file__}, not from {folder}"
        )
    return module


def run(args: argparse.Namespace) -> int:
    """Run the benchmarks (:mod:`benchmarks.bench_model`) and print the figures."""
    if args.train_steps is not None and args.train_steps < 0:
        raise ValueError(f"--train-steps must be >= 0, got {args.train_steps}")
    return load_benchmarks().main(quick=args.quick, as_json=args.json,
                                  train_steps=args.train_steps)  # fmt: skip
