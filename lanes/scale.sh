#!/usr/bin/env bash
# Diagnosis arm 4 (scale) on HammerCleanup: goal and time-I on {100, 300, 1000} generated demos x {5000, 20000}
# steps (100 x 5000 is arm 1's baseline), then time-I on 1000 x 50000 and BC-RNN on 1000 (arm 7). The larger
# files are generated once from the default sources (attempt i is the same attempt in every file, so each
# file's demos start with the smaller one's). Usage: lanes/scale.sh [demo counts...]. Resumable.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
eval_cell() { python 06_eval.py --task hammer_cleanup --threads 1 --workers 1 --results results/diagnosis "$@"; }
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(300 1000)
for n in "${counts[@]}"; do
  file=data/hammer_cleanup_d$n.hdf5
  [ -f "$file" ] || python -m datagen.mimicgen --task hammer_cleanup --n "$n" --workers "${GEN_WORKERS:-1}" \
    --source data/hammer_cleanup_source.hdf5 --out "$file"
  for steps in 5000 20000; do
    for policy in goal time-1; do
      eval_cell --policy "$policy" --dataset "$file" --demos "$n" --steps "$steps" --run "runs/diag/scale/d$n-s$steps/$policy"
    done
  done
done
eval_cell --policy goal --steps 20000 --run runs/diag/scale/d100-s20000/goal
eval_cell --policy time-1 --steps 20000 --run runs/diag/scale/d100-s20000/time-1
eval_cell --policy time-1 --dataset data/hammer_cleanup_d1000.hdf5 --demos 1000 --steps 50000 --run runs/diag/scale/d1000-s50000/time-1
eval_cell --policy bc-rnn --dataset data/hammer_cleanup_d1000.hdf5 --demos 1000 --run runs/diag/bc-rnn/1000
