#!/usr/bin/env bash
# Issue 27's GPU goals in one run: the compensate job on both presets (all three modes, both experiments) cold and
# warm against a baseline tree, and many recordings in one batched job (benchmarks/recordings.py).
# Usage: RECORDINGS=10,100,1000 COMPENSATE='phantom pig_kidney' REAL_TISSUE=0,1 [REAL_TISSUE_PARTS=whole,joint]
#        benchmarks/gpu_studies.sh OUT_DIR [BASE_TREE]
# (each part only when its variable is set; BASE_TREE: a `git archive` of the baseline commit)
set -uo pipefail
out=${1:?usage: gpu_studies.sh OUT_DIR [BASE_TREE]}
base=${2:-}
root=$(pwd)
work=$(mktemp -d)
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
timed() {  # name, tree, then the command line's arguments
  local name=$1 tree=$2; shift 2
  echo "=== $name ($tree): $*"
  (cd "$tree" && PYTHONPATH="$tree:${PYTHONPATH:-}" /usr/bin/time -v python -m axial_jax "$@" --quiet \
     --out "$work/$name" 2> "$work/$name.time" | tail -3)
  grep -E "Elapsed|Maximum resident|Exit status" "$work/$name.time"
  grep -E "error|Traceback" "$work/$name.time" | head -3
}
if [ -n "${RECORDINGS:-}" ]; then
  echo "=== recordings"
AXIAL_JAX_CACHE="$work/cache_new" PYTHONPATH="$root:${PYTHONPATH:-}" /usr/bin/time -v python benchmarks/recordings.py \
  --recordings "$RECORDINGS" \
  --quiet --out "$work/recordings" 2> "$work/recordings.time"
grep -E "Elapsed|Maximum resident|Exit status" "$work/recordings.time"
fi
for tissue in ${COMPENSATE:-}; do
  for pass in cold warm; do
    AXIAL_JAX_CACHE="$work/cache_new" timed "new_${tissue}_$pass" "$root" compensate --tissue $tissue \
      --experiment all --mode direct,nominal,patient
  done
done
if [ -n "$base" ] && [ -n "${COMPENSATE:-}" ]; then
  for pass in cold warm; do
    AXIAL_JAX_CACHE="$work/cache_base" timed "base_phantom_$pass" "$base" compensate --tissue phantom \
      --experiment all --mode direct,nominal,patient
  done
fi
if [ -n "${REAL_TISSUE:-}" ]; then
  echo "=== real_tissue"
  (cd benchmarks && AXIAL_JAX_CACHE="$work/cache_new" PYTHONPATH="$root:${PYTHONPATH:-}" /usr/bin/time -v \
     python real_tissue.py --seeds "$REAL_TISSUE" \
     --parts "${REAL_TISSUE_PARTS:-whole}" --quiet --out "$work/real_tissue" 2> "$work/real_tissue.time")
  grep -E "Elapsed|Maximum resident|Exit status" "$work/real_tissue.time"
fi
tar czf "$out/gpu.tgz" -C "$work" --exclude='cache_*' .
