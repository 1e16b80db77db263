"""Agents for the crane envs: SB3 training, classical baselines, evaluation."""


def single_threaded_blas() -> None:
    """Ask BLAS for one thread, for the command lines (before numpy is imported).

    The controllers solve many small (10 x 10) Riccati equations and matrix
    products per episode; multi-threaded BLAS makes those several times slower
    on a small machine (measured 6x on 2 busy cores). Called by ``train.py``
    and ``python -m agents.evaluate`` only; a variable the user set wins.
    """
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
