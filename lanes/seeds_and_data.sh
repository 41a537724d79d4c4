#!/usr/bin/env bash
# Diagnosis arms 6 (training seeds) and 2 (data origin) on HammerCleanup, goal and time-I, course scale;
# records in results/diagnosis. Each arm's runs have folders of their own. Resumable: rerun to continue.
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
eval_cell() { python 06_eval.py --task hammer_cleanup --threads 1 --workers 1 --results results/diagnosis "$@"; }
# arm 6: two more training seeds on the default data (seed 0 is arm 1's horizon-500 cell)
for seed in 1 2; do
  for policy in goal time-1; do
    eval_cell --policy "$policy" --seed "$seed" --run "runs/diag/seed$seed/$policy"
  done
done
# arm 2: the scripted expert's demos collected directly
for policy in goal time-1; do
  eval_cell --policy "$policy" --demos-from scripted --run "runs/diag/scripted/$policy"
done
# arm 2: generated from 10 scripted sources (01's collect), beside their own generated file
src=data/diag_scripted_sources
if [ ! -f "$src/hammer_cleanup_generated.hdf5" ]; then
  python 01_data.py collect --task hammer_cleanup --n 10 --valid-frac 0 --out "$src/hammer_cleanup_source.hdf5"
  python -m datagen.mimicgen --task hammer_cleanup --n 100 --source "$src/hammer_cleanup_source.hdf5" \
    --out "$src/hammer_cleanup_generated.hdf5"
fi
for policy in goal time-1; do
  eval_cell --policy "$policy" --dataset "$src/hammer_cleanup_generated.hdf5" --run "runs/diag/gen_scripted/$policy"
done
