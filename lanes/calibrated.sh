#!/usr/bin/env bash
# Diagnosis arm 2's fourth source on HammerCleanup: MimicGen's demos generated from 10 sources of the operator
# model at the pace calibrated on Square (datagen/teleop.py --operator calibrated), goal and time-I at the course
# scale; records in results/diagnosis. Usage: [SEED=n] lanes/calibrated.sh [policy ...] (default: goal time-1,
# training seed 0; arm 6 trains seeds 1 and 2 on the same file; two lanes may share the file, the second waits
# for it). Resumable: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
src=data/diag_calibrated_sources
policies=("$@")
[ ${#policies[@]} -gt 0 ] || policies=(goal time-1)
if [ ! -f "$src/hammer_cleanup_generated.hdf5" ]; then
  python -m datagen.teleop --task hammer_cleanup --n 10 --operator calibrated --out "$src/hammer_cleanup_source.hdf5"
  python -m datagen.mimicgen --task hammer_cleanup --n 100 --source "$src/hammer_cleanup_source.hdf5" \
    --out "$src/hammer_cleanup_generated.hdf5"
fi
seed=${SEED:-0}
runs=runs/diag/gen_calibrated
[ "$seed" = 0 ] || runs=$runs/seed$seed
for policy in "${policies[@]}"; do
  python 06_eval.py --task hammer_cleanup --policy "$policy" --seed "$seed" --threads 1 --workers 1 \
    --results results/diagnosis --dataset "$src/hammer_cleanup_generated.hdf5" --run "$runs/$policy"
done
