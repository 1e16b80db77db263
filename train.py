"""Train a sway-suppression agent: a thin shim over :mod:`agents.train`.

python train.py                      # PPO on crane_env/CraneTransport-v0, then the evaluation table
python train.py --algo sac --env crane_env/CraneSwayDamping-v0 -n 200000 --seed 1
python train.py --resume             # continue an interrupted run
"""

import sys

import agents

agents.single_threaded_blas()  # before numpy loads: small Riccati solves (agents/__init__.py)

from agents.train import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
