#!/usr/bin/env bash
# The C output against the Rust output on the tri-rotor (issue 32): emits models/trirotor.toml as C (`feedlin-codegen emit --lang c`),
# compiles it with gcc -O3 (as tools/bench_vs_casadi.sh compiles CasADi's C: no -march flags, -fno-semantic-interposition) into a shared
# library, runs benches/c_output.rs (every function checked against Rust to 1e-14 first, all timed round-robin in one process), then
# callgrind's instructions per call of each kernel (total, and within the generated code: the Rust wrappers and trirotor:: functions,
# or the C library, libm excluded).
# Usage: tools/bench_c.sh [ROUNDS]   (FEEDLIN_CODEGEN=generator binary, CC=compiler, CFLAGS to replace "-O3"; NO_CALLGRIND=1 skips the counts; COUNT_ROUNDS passes, default 4)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$root"
# The generator: $FEEDLIN_CODEGEN, or cargo run.
if [ -n "${FEEDLIN_CODEGEN:-}" ]; then gen=("$FEEDLIN_CODEGEN"); else gen=(cargo run --quiet --release -p feedlin-codegen --); fi
"${gen[@]}" emit models/trirotor.toml --lang c --out-dir "$work"
"${CC:-gcc}" ${CFLAGS:--O3} -fPIC -fno-semantic-interposition -shared -o "$work/libtrirotor_c.so" "$work/trirotor.c" -lm
export FEEDLIN_C_LIB="$work/libtrirotor_c.so"
TIMES_JSON="$work/times.json" ROUNDS="${1:-300}" cargo bench --quiet --bench c_output
if [ -n "${NO_CALLGRIND:-}" ] || ! command -v valgrind >/dev/null; then
  echo "no instruction counts (valgrind missing or NO_CALLGRIND set)"
  exit 0
fi
bin="$(cargo bench --bench c_output --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json, sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "c_output":
        print(m["executable"])')"
echo
echo "callgrind (valgrind --tool=callgrind --toggle-collect=fl_measure, ${COUNT_ROUNDS:-4} passes over the states per kernel):"
python3 - "$bin" "$work" <<'PY'
import json, os, re, subprocess, sys
bin_, work = sys.argv[1], sys.argv[2]
OWN = re.compile(r"(c_output::(bb|fbb|law|full_law)$|trirotor::)")

def count(key):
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
            if after:
                after = False
                continue
            cost[(ob, fn)] = cost.get((ob, fn), 0) + int(line.split()[1])
    total = sum(cost.values())
    libm = sum(v for (o, f), v in cost.items() if "libm" in os.path.basename(o))
    if key.endswith("|C"):
        own = sum(v for (o, f), v in cost.items() if os.path.basename(o) == "libtrirotor_c.so")
    else:
        own = sum(v for (o, f), v in cost.items() if os.path.basename(o) == os.path.basename(bin_) and OWN.search(f))
    return total / calls, own / calls, libm / calls

print("| function | Rust instr. total (own, libm) | C instr. total (own, libm) | C / Rust, own |")
print("|---|---|---|---|")
for f in ["b_beta", "full_b_beta", "law", "full_law"]:
    r, c = count(f + "|Rust"), count(f + "|C")
    print("| %s | %d (%d, %d) | %d (%d, %d) | %.2f |" % (f, *map(round, r), *map(round, c), c[1] / r[1]))
PY
