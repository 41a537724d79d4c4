#!/usr/bin/env bash
# Diagnosis arms 3 (goal source) and 7 (plain BC-RNN, 100 demos) on HammerCleanup, course scale; records in
# results/diagnosis. Reuses arm 1's baseline runs (runs/hammer_cleanup/state/course/<policy>). Resumable.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
eval_cell() { python 06_eval.py --task hammer_cleanup --threads 1 --workers 1 --results results/diagnosis "$@"; }
# arm 3: first the gap between the expert's trial goals and the training goals, then goals drawn by generation
eval_cell --policy goal                                   # the baseline (and its stored trial goals)
python -m paper.diagnosis goal-gap --dataset data/hammer_cleanup.hdf5
for policy in goal time-1; do
  eval_cell --policy "$policy" --goal-source generated
done
# arm 7: the goal policy without its goal, on the same 100 demos
eval_cell --policy bc-rnn --run runs/diag/bc-rnn/100
