#!/usr/bin/env bash
# The GPU benchmarks of issues 11, 13 and 14 in one run: the MJX step's variants (constant-inverse lean, MJX-solve
# lean, generic: time, kernels, stages), today's MJX job against the reduced engine on the same card, noise-free
# and noisy (stall rule), the 6-parameter identification, throughput per engine, one patient's identification
# and plan between two needles.
# Usage: benchmarks/gpu_run.sh OUT_DIR   (writes OUT_DIR/gpu.tgz and prints every summary)
set -uo pipefail
out=${1:?usage: gpu_run.sh OUT_DIR}
work=$(mktemp -d)
export AXIAL_JAX_CACHE="$work/cache"
run() {  # name, then the benchmark's arguments
  local name=$1; shift
  echo "=== $name: $*"
  /usr/bin/time -v python "$@" --quiet --out "$work/$name" 2> "$work/$name.time" | tail -30
  grep -E "Elapsed|Maximum resident" "$work/$name.time"
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
git rev-parse HEAD 2>/dev/null || true
noisy="--noise 0.02 --deformation-noise 0.01 --stall 15"
six="--fit k_N_per_mm,c_Ns_per_mm,friction_scale,contact_mm,force_bias_N,cutting_force_N"
echo "=== profile_step"
python benchmarks/profile_step.py --unrolls 1 --reps 2 --out "$work/profile" | tail -40
run rs_mjx benchmarks/repeat_stats.py --engine mjx
run rs_reduced benchmarks/repeat_stats.py --engine reduced
run rs_reduced_again benchmarks/repeat_stats.py --engine reduced
run rs_reduced_noisy benchmarks/repeat_stats.py --engine reduced $noisy
run rs_mjx_noisy benchmarks/repeat_stats.py --engine mjx $noisy
run rs_reduced_six benchmarks/repeat_stats.py --engine reduced $noisy $six
run rs_reduced_two_20mm benchmarks/repeat_stats.py --engine reduced $noisy --depth-mm 20
run rs_reduced_six_20mm benchmarks/repeat_stats.py --engine reduced $noisy $six --depth-mm 20
echo "=== throughput"
python benchmarks/throughput.py --batches 1500,15000,60000 --engines mjx,reduced --out "$work/throughput" | tail -20
python benchmarks/throughput.py --batches 150000 --engines reduced --out "$work/throughput_big" | tail -8
echo "=== patient_timing"
python benchmarks/patient_timing.py --tissue pig_kidney --depths 30,80 --out "$work/patient_timing" | tail -8
tar czf "$out/gpu.tgz" -C "$work" --exclude=cache .
