#!/usr/bin/env bash
# The CPU jobs of issues 11 and 14, timed from the shell as a user runs them (warm compile cache:
# each job runs twice, the second time is the one that counts), with the default engine (auto: the exact
# reduced engine for this scene) and the default on MJX beside it. The README tour's noisy 20-repeat job
# is not run on MJX: it needs about 90 s an iteration on 2 cores. Usage: benchmarks/cpu_goals.sh OUT_DIR
set -uo pipefail
out=${1:?usage: cpu_goals.sh OUT_DIR}
mkdir -p "$out"
export AXIAL_JAX_CACHE="$out/cache"
timed() {  # name, then the command
  local name=$1; shift
  for pass in cold warm; do
    local start=$(date +%s.%N)
    "$@" > "$out/$name.$pass.log" 2>&1
    local rc=$?
    echo "$name ($pass): $(echo "$(date +%s.%N) - $start" | bc) s, exit $rc; $(grep -v '^warning' "$out/$name.$pass.log" | tail -1)"
  done
}
python -m axial_jax simulate --noise 0.02 --deformation-noise 0.01 --seed 1 --out "$out/ref60.csv" > /dev/null
python -m axial_jax simulate --depth 20 --no-rotation --noise 0.02 --deformation-noise 0.01 --seed 1 --out "$out/ref20.csv" > /dev/null
six=k_N_per_mm,c_Ns_per_mm,friction_scale,contact_mm,force_bias_N,cutting_force_N
timed default python -m axial_jax identify --quiet --out "$out/default"
timed default_mjx python -m axial_jax identify --engine mjx --quiet --out "$out/default_mjx"
timed tour_noisy python -m axial_jax identify --reference "$out/ref60.csv" --repeats 20 --quiet --out "$out/tour"
timed two_20mm python -m axial_jax identify --reference "$out/ref20.csv" --quiet --out "$out/two_20mm"
timed six_20mm python -m axial_jax identify --reference "$out/ref20.csv" --fit "$six" --quiet --out "$out/six_20mm"
for d in two_20mm six_20mm tour; do
  python - "$out/$d/result.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
print(sys.argv[1].split("/")[-2], {n: round(p["value"], 4) for n, p in r["parameters"].items() if p["free"]},
      "stops", r["stop_reasons"], "iterations", [x["iterations"] for x in r["repeats"]][:5],
      "rollout_steps %.3g" % r["rollout_steps"], "wall_s %.1f" % r["wall_s"])
PY
done
