"""crane_env: flexible multibody model and Gymnasium environments of self-erecting tower cranes.

The model follows Rauscher & Sawodny's flexible multibody description of a
bottom-slewing (self-erecting) tower crane: a tower of two rigid bodies with an
elastic spherical joint, a jib with a radial spring and Ritz-discretised
slewing bending, and a double pendulum for hook and payload, driven by
prescribed slewing, trolley and hoist accelerations.

Main entry points:

* :func:`crane_env.datasheet.structure.load_parameters`: data sheet -> model parameters.
* :class:`crane_env.model.simulation.CraneModel`: compiled simulation of one crane;
  :class:`crane_env.model.simulation.BatchModel` for N cranes in one call.
* :mod:`crane_env.modal.analysis`: modal analysis (paper Section 4).
* ``gymnasium.make("crane_env/CraneTransport-v0")`` and
  ``"crane_env/CraneSwayDamping-v0"``: the environments (:mod:`crane_env.envs`).
* ``crane-env`` (or ``python -m crane_env``): the command line (:mod:`crane_env.cli`).
"""

import os as _os

# numba's parallel kernels (the vector env's batch) and PyTorch both run on OpenMP
# (GNU libgomp here). Its default wait keeps idle worker threads spinning after every
# parallel region; on a loaded machine with few cores they starve the other library's
# thread (SAC's gradient steps between vector-env steps ran ten times slower). Unless
# the user chose a policy: passive waiting after a short spin (GOMP_SPINCOUNT, about
# 0.1 ms), which keeps the back-to-back parallel regions of one batch step warm
# (docs/benchmarks.md). OpenMP reads both when it starts: this holds where crane_env
# is imported before torch and before any parallel kernel runs.
if "OMP_WAIT_POLICY" not in _os.environ and "GOMP_SPINCOUNT" not in _os.environ:
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    _os.environ["GOMP_SPINCOUNT"] = "100000"

from crane_env.model.parameters import CraneParameters, DriveLimits, OperatingPoint  # noqa: E402

__version__ = "0.1.0"

#: Registered Gymnasium ids (``gymnasium.make(id)`` after ``import crane_env``).
ENV_IDS = ("crane_env/CraneTransport-v0", "crane_env/CraneSwayDamping-v0")
MAX_EPISODE_STEPS = {"crane_env/CraneTransport-v0": 1200, "crane_env/CraneSwayDamping-v0": 600}


def _register_envs() -> None:
    """Register the envs by entry-point strings (no heavy imports here)."""
    from gymnasium.envs.registration import register, registry

    names = {"CraneTransport": "CraneTransport", "CraneSwayDamping": "CraneSwayDamping"}
    for env_id in ENV_IDS:
        if env_id in registry:
            continue
        name = names[env_id.split("/")[1].split("-")[0]]
        register(
            id=env_id,
            entry_point=f"crane_env.envs.crane:{name}Env",
            vector_entry_point=f"crane_env.envs.vector:{name}VectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS[env_id],
        )


_register_envs()

__all__ = ["CraneParameters", "DriveLimits", "OperatingPoint", "ENV_IDS", "__version__"]
