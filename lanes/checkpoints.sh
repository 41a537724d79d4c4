#!/usr/bin/env bash
# Diagnosis arm 5 (checkpoint) on HammerCleanup: one 20000-step time-I run keeping a checkpoint every 2000
# steps; each kept checkpoint evaluated with 1 seed x 20 rollouts, the last with the usual 3 seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
run=runs/diag/checkpoints/time-1
python 05_train.py --task hammer_cleanup --policy time-1 --scale course --steps 20000 --keep-every 2000 \
  --threads 1 --run "$run" --resume
for step in 2000 4000 6000 8000 10000 12000 14000 16000 18000 20000; do
  python 06_eval.py --task hammer_cleanup --policy time-1 --steps 20000 --keep-every 2000 --at-step "$step" \
    --seeds 1 --threads 1 --workers 1 --run "$run" --results results/diagnosis
done
python 06_eval.py --task hammer_cleanup --policy time-1 --steps 20000 --keep-every 2000 --threads 1 --workers 1 \
  --run "$run" --results results/diagnosis
