#!/usr/bin/env bash
# Side-by-side benchmark of feedlin's generated tri-rotor laws against CasADi's generated C (issue 8) and, where installed,
# wrenfold's Rust and C++ and SymForce's C++ (issue 23), all derived from models/trirotor.toml by their own scripts in tools/.
# Needs python3 with `pip install casadi`, gcc and cargo; optional peers: `pip install wrenfold` (rustc and g++), `pip install symforce`
# (g++, Eigen from the casadi wheel); instruction counts need valgrind. A peer whose package is missing is skipped and said so.
# Usage: tools/bench_vs_casadi.sh [ROUNDS]   (COUNT_ROUNDS=n passes per kernel under callgrind, default 4; NO_CALLGRIND=1 skips the counts)
# Prints the operation counts, the timing table of benches/vs_casadi.rs (every kernel checked against CasADi to 1e-10 first, all timed
# round-robin in one process), then one table with ns per call beside callgrind's instructions per call (total, and without libm).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$root"
echo "CasADi derivation (tools/casadi_trirotor.py):"
python3 tools/casadi_trirotor.py models/trirotor.toml "$work"
# The same optimisation level as the issue asks for, no -march flags (rustc builds for the baseline target too). -fno-semantic-interposition
# lets gcc inline CasADi's own helpers (casadi_sq) as in a static build: without it each square is a PLT call (+248 instructions per full_bb).
gcc -O3 -fPIC -fno-semantic-interposition -shared -o "$work/libcasadi_kernels.so" "$work/casadi_kernels.c"
peers=()
if python3 -c "import wrenfold" 2>/dev/null; then
  echo "wrenfold derivation (tools/wrenfold_trirotor.py):"
  python3 tools/wrenfold_trirotor.py models/trirotor.toml "$work"
  # rustc at cargo's release settings (opt-level 3, default codegen units), no target-cpu, as the bench itself.
  rustc --edition 2021 -C opt-level=3 --crate-type cdylib --crate-name wrenfold_kernels \
    -o "$work/libwrenfold_rs.so" "$work/wrenfold_kernels.rs"
  g++ -O3 -fPIC -fno-semantic-interposition -shared -std=c++17 -o "$work/libwrenfold_cpp.so" "$work/wrenfold_kernels.cpp"
  peers+=("wrenfold Rust=$work/libwrenfold_rs.so:wf_" "wrenfold C++=$work/libwrenfold_cpp.so:wfc_")
else
  echo "wrenfold not importable (pip install wrenfold): its columns are skipped"
fi
if python3 -c "import symforce" 2>/dev/null; then
  echo "SymForce derivation (tools/symforce_trirotor.py):"
  python3 tools/symforce_trirotor.py models/trirotor.toml "$work" 2>/dev/null
  eigen="$(python3 -c 'import casadi, os; print(os.path.join(os.path.dirname(casadi.__file__), "include", "eigen3"))')"
  g++ -O3 -fPIC -fno-semantic-interposition -shared -std=c++17 -I"$eigen" -I"$work" -o "$work/libsymforce.so" "$work/symforce_kernels.cpp"
  peers+=("SymForce C++=$work/libsymforce.so:sf_")
else
  echo "symforce not importable (pip install symforce): its column is skipped"
fi
peer_list="$(IFS=,; echo "${peers[*]:-}")"
echo "feedlin operation counts (feedlin-codegen report --json):"
cargo run --quiet --release -p feedlin-codegen -- report models/trirotor.toml --json 2>/dev/null \
  | python3 -c '
import json, sys, pathlib
r = json.load(sys.stdin)
ops = {o["function"]: o["after"] for o in r["operation_counts"]}
cas = json.load(open(sys.argv[1]))
work = pathlib.Path(sys.argv[1]).parent
def peer(name):
    f = work / (name + "_ops.json")
    return json.loads(f.read_text()) if f.exists() else {}
wf, sf = peer("wrenfold"), peer("symforce")
print("| function | feedlin ops | CasADi ops | wrenfold ops | SymForce ops |")
print("|---|---|---|---|---|")
print("| plant b + beta | %d | %d | %s | %s |" % (ops["b_beta"], cas["plant_bb"], wf.get("plant_bb_ops", ""), sf.get("plant_bb_ops", "")))
print("| full b_f + beta_f | %d | %d | %s | %s |" % (ops["full_b_beta"], cas["full_bb"], wf.get("full_bb_ops", ""), sf.get("full_bb_ops", "")))
two = sum(ops[k] for k in ["b_beta", "b_dot", "beta_dot", "xdot", "drive", "reference", "reference_jacobian", "act_b", "act_beta"])
print("| two-stage kernels, composed (no solves) | %d | %d | | |" % (two, cas["plant_bb"] + cas["two_aux"]))
fused = sum(ops[k] for k in ["b_beta_rates", "reference_with_jacobian", "act_b_beta"])
print("| two-stage kernels, fused: b_beta_rates, reference_with_jacobian, act_b_beta (no solves) | %d | %d | | |" % (fused, cas["plant_bb"] + cas["two_aux"]))
' "$work/casadi_ops.json"
export CASADI_KERNELS="$work/libcasadi_kernels.so" PEER_KERNELS="$peer_list"
TIMES_JSON="$work/times.json" ROUNDS="${1:-300}" cargo bench --quiet --bench vs_casadi
if [ -n "${NO_CALLGRIND:-}" ] || ! command -v valgrind >/dev/null; then
  echo "no instruction counts (valgrind missing or NO_CALLGRIND set)"
  exit 0
fi
bin="$(cargo bench --bench vs_casadi --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json, sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "vs_casadi":
        print(m["executable"])')"
echo
echo "callgrind (valgrind --tool=callgrind --toggle-collect=fl_measure, ${COUNT_ROUNDS:-4} passes over the states per kernel):"
python3 - "$bin" "$work" <<'EOF'
import json, os, re, subprocess, sys
bin_, work = sys.argv[1], sys.argv[2]
times = json.load(open(os.path.join(work, "times.json")))
rows, cols = [], []
for key in times:
    r, c = key.split("|")
    rows += [r] if r not in rows else []
    cols += [c] if c not in cols else []
# The generated code of each column: feedlin's kernels are inlined into the bench's non-inlined wrappers (bb, fbb, law, full_law,
# feedlin_two_stage) or stay trirotor:: functions; CasADi and the peers are their shared objects, plus the same non-inlined solve
# (lu_solve6, out of line behind unrolled_solve) and CasADi's two-stage glue (casadi_two_stage, which runs the same emitted factorisation as feedlin's step).
FEEDLIN = re.compile(r"(vs_casadi::(bb|fbb|law|full_law|feedlin_two_stage)$|trirotor::)")
SOLVE = re.compile(r"(vs_casadi::(unrolled_solve|casadi_two_stage)$|trirotor::)")
OBJ = {"CasADi": "libcasadi_kernels.so", "wrenfold Rust": "libwrenfold_rs.so", "wrenfold C++": "libwrenfold_cpp.so",
       "SymForce C++": "libsymforce.so"}


def count(key, col):
    """Instructions per call inside fl_measure: total, the generated code's own (kernel and solve, libm excluded), libm."""
    out = os.path.join(work, "cg.out")
    run = subprocess.run(["valgrind", "--tool=callgrind", "--toggle-collect=fl_measure", "--compress-strings=no",
                          "--callgrind-out-file=" + out, bin_],
                         env=dict(os.environ, COUNT_KERNEL=key), capture_output=True, text=True, check=True)
    calls = int(run.stdout.split("calls")[1].split()[0])
    ob, fn, cost, after = "", "", {}, False
    for line in open(out):
        if line.startswith("ob="):
            ob = line[3:].strip()
        elif line.startswith("fn="):
            fn = line[3:].strip()
        elif line.startswith("calls="):
            after = True
        elif line[:1].isdigit() or line[:1] in "+-*":
            if after:  # the inclusive cost of a call: counted where it is spent
                after = False
                continue
            cost[(ob, fn)] = cost.get((ob, fn), 0) + int(line.split()[1])
    total = sum(cost.values())
    libm = sum(v for (o, f), v in cost.items() if "libm" in os.path.basename(o))
    if col == "feedlin":
        own = sum(v for (o, f), v in cost.items() if os.path.basename(o) == os.path.basename(bin_) and FEEDLIN.search(f))
    else:
        own = sum(v for (o, f), v in cost.items() if os.path.basename(o) == OBJ[col] or SOLVE.search(f))
    return total / calls, own / calls, libm / calls


print("| quantity | " + " | ".join(c + " ns / instr. total (own, libm)" for c in cols)
      + " | feedlin / best peer, ns | feedlin / best peer, own instr. |")
print("|---|" + "---|" * (len(cols) + 2))
for r in rows:
    cells, ns, own = [], {}, {}
    for c in cols:
        key = r + "|" + c
        if key not in times:
            cells.append("")
            continue
        tot, o, libm = count(key, c)
        ns[c], own[c] = times[key][0], o
        cells.append("%.1f / %d (%d, %d)" % (ns[c], round(tot), round(o), round(libm)))
    peers = [c for c in ns if c != "feedlin"]
    print("| %s | %s | %.2f | %.2f |" % (r, " | ".join(cells), ns["feedlin"] / min(ns[c] for c in peers),
                                        own["feedlin"] / min(own[c] for c in peers)))
print("own: instructions in the generated code (feedlin's wrappers and trirotor:: functions; each peer's shared object), with the")
print("non-inlined lu_solve6 of the law rows and CasADi's step glue; total adds libm and the harness (argument arrays, copies).")
EOF
