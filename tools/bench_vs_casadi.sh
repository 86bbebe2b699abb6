#!/usr/bin/env bash
# Side-by-side benchmark of feedlin's generated tri-rotor laws against CasADi's generated C (issue 8).
# Needs python3 with `pip install casadi`, gcc and cargo. Usage: tools/bench_vs_casadi.sh [ROUNDS]
# Prints CasADi's and feedlin's operation counts, then the timing table of benches/vs_casadi.rs.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$root"
echo "CasADi derivation (tools/casadi_trirotor.py):"
python3 tools/casadi_trirotor.py models/trirotor.toml "$work"
# The same optimisation level as the issue asks for, no -march flags (rustc builds for the baseline target too).
gcc -O3 -fPIC -shared -o "$work/libcasadi_kernels.so" "$work/casadi_kernels.c"
echo "feedlin operation counts (feedlin-codegen report --json):"
cargo run --quiet --release -p feedlin-codegen -- report models/trirotor.toml --json 2>/dev/null \
  | python3 -c '
import json, sys
r = json.load(sys.stdin)
ops = {o["function"]: o["after"] for o in r["operation_counts"]}
cas = json.load(open(sys.argv[1]))
print("| function | feedlin ops | CasADi ops |")
print("|---|---|---|")
print("| plant b + beta | %d | %d |" % (ops["b_beta"], cas["plant_bb"]))
print("| full b_f + beta_f | %d | %d |" % (ops["full_b_beta"], cas["full_bb"]))
two = sum(ops[k] for k in ["b_beta", "b_dot", "beta_dot", "xdot", "drive", "reference", "reference_jacobian", "act_b", "act_beta"])
print("| two-stage kernels, composed (no solves) | %d | %d |" % (two, cas["plant_bb"] + cas["two_aux"]))
fused = sum(ops[k] for k in ["b_beta_rates", "reference_with_jacobian", "act_b_beta"])
print("| two-stage kernels, fused: b_beta_rates, reference_with_jacobian, act_b_beta (no solves) | %d | %d |" % (fused, cas["plant_bb"] + cas["two_aux"]))
' "$work/casadi_ops.json"
CASADI_KERNELS="$work/libcasadi_kernels.so" ROUNDS="${1:-300}" cargo bench --quiet --bench vs_casadi
