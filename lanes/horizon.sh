#!/usr/bin/env bash
# Diagnosis arm 1 (horizon) on HammerCleanup: the course checkpoints of goal and time-I, evaluated at the
# task's horizon (500), 1000 and 1500; records in results/diagnosis. Resumable: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
for policy in goal time-1; do
  for horizon in 0 1000 1500; do
    python 06_eval.py --task hammer_cleanup --policy "$policy" --threads 1 --workers 1 \
      --results results/diagnosis --horizon "$horizon"
  done
done
