"""Gymnasium environments, registered on ``import crane_env``.

* ``crane_env/CraneTransport-v0``: move the payload to a target and hold it there.
* ``crane_env/CraneSwayDamping-v0``: damp sway and structural vibration at a set point.
"""

from __future__ import annotations

from crane_env import ENV_IDS, MAX_EPISODE_STEPS
from crane_env.envs.crane import CraneEnv, CraneSwayDampingEnv, CraneTransportEnv

__all__ = ["CraneEnv", "CraneTransportEnv", "CraneSwayDampingEnv", "ENV_IDS", "MAX_EPISODE_STEPS"]
