"""Train a sway-suppression agent: a thin shim over :mod:`agents.train`.

python train.py                      # PPO on crane_env/CraneTransport-v0, then the evaluation table
python train.py --algo sac --env crane_env/CraneSwayDamping-v0 -n 200000 --seed 1
python train.py --resume             # continue an interrupted run
"""

import sys

from agents.train import main  # imports agents first: single-threaded BLAS, see agents/__init__

if __name__ == "__main__":
    sys.exit(main())
