"""Agents for the crane envs: SB3 training, classical baselines, evaluation.

The controllers here solve many small (10 x 10) Riccati equations and
matrix products per episode; multi-threaded BLAS makes those several times
slower on a small machine (measured 6x on 2 busy cores). Unless the user chose
otherwise, BLAS runs single-threaded when ``agents`` is imported before numpy
(as with ``python train.py`` and ``python -m agents.evaluate``).
"""

import os as _os
import sys as _sys

if "numpy" not in _sys.modules:
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        _os.environ.setdefault(_var, "1")
