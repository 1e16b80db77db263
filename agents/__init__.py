"""Agents for the crane envs: SB3 and RLlib training, classical baselines, evaluation.

* :mod:`agents.train` (``train.py``, ``python -m agents.train``): train an agent;
  :mod:`agents.rllib` its RLlib engine; :mod:`agents.sweep` hyperparameter sweeps.
* :mod:`agents.evaluate` (``python -m agents.evaluate``): policies side by side,
  reported by :mod:`agents.report`, against the drive-limit bound of
  :mod:`agents.bounds`; :mod:`agents.sway_batch` measures the residual sway of
  its vector route's episodes in one batch.
* :mod:`agents.runs`: run folders, hyperparameters and run configs.
* :mod:`agents.baselines`: classical controllers; :mod:`agents.residual`: residual
  agents on them; :mod:`agents.policy`: the interface they share.
"""
