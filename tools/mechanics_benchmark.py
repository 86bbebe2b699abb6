#!/usr/bin/env python3
"""Mechanics benchmark (issue 34): in one run, feedlin's complete generation (`feedlin-codegen report --json`: equations of motion, laws,
zero dynamics, operation counts) of the n-link pendulum on a cart (tools/pendulum_cart.py, T written from the velocity components) against
SymPy's Kane derivation of the same system (`sympy.physics.mechanics.models.n_link_pendulum_on_cart`) and, where the `symengine` Python
package installs, a Lagrange derivation of M and the forcing terms in SymEngine; plus feedlin on the planar arm with distinct links written
from components (tools/nlink_arm.py --links). CPU seconds of each process (children's rusage), one run each, every derivation in a fresh
process; a derivation past --timeout seconds is reported as such. Prints Markdown tables with the published PyDy and SymEngine figures
beside them and writes a log-log PNG.

Usage: python3 tools/mechanics_benchmark.py OUT.png [--cart 2,4,8,16,32] [--arm 2,4,6,8,10] [--timeout 600] [--replot OUT.json]
(run from the repository root; needs the release feedlin-codegen binary: cargo test --release --workspace --no-run builds it)\nThe measurements are also written beside the PNG as OUT.json.
"""
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import nlink_arm  # noqa: E402
import pendulum_cart  # noqa: E402

PUBLISHED = [
    ("SymEngine (SymPy PR 11002, 2016): n = 60 derived in 23 s", 60, 23.0),
    ("PyDy code generation with a symbolic linear solve (PyDy issue 536): n = 8 in 68 s", 8, 68.0),
    ("PyDy code generation with a symbolic linear solve (PyDy issue 536): n = 10 in 3906 s", 10, 3906.0),
]

SYMPY = """
import sys, time
from sympy.physics.mechanics.models import n_link_pendulum_on_cart
t = time.process_time()
kane = n_link_pendulum_on_cart(int(sys.argv[1]), cart_force=True, joint_torques=False)
print(time.process_time() - t)
"""

# The same system by Lagrange's method in SymEngine: M = d2T/du2 and the forcing Q - h, nothing simplified (what feedlin's mechanics stage forms).
SYMENGINE = """
import sys, time
import symengine as se
n = int(sys.argv[1])
t = time.process_time()
q = se.symbols(f"q0:{n + 1}"); u = se.symbols(f"u0:{n + 1}")
m = se.symbols(f"m0:{n + 1}"); l = se.symbols(f"l0:{n}"); g, F = se.symbols("g F")
vx, vy, y = u[0], 0, 0
T = m[0] * u[0] ** 2 / 2
V = 0
for i in range(n):
    vx = vx - l[i] * se.cos(q[i + 1]) * u[i + 1]
    vy = vy - l[i] * se.sin(q[i + 1]) * u[i + 1]
    y = y + l[i] * se.cos(q[i + 1])
    T = T + m[i + 1] * (vx ** 2 + vy ** 2) / 2
    V = V + m[i + 1] * g * y
N = n + 1
dT = [T.diff(u[j]) for j in range(N)]
M = [[dT[j].diff(u[k]) for k in range(N)] for j in range(N)]
force = [(F if i == 0 else 0) - V.diff(q[i]) - sum((M[i][j].diff(q[k]) - M[j][k].diff(q[i]) / 2) * u[j] * u[k] for j in range(N) for k in range(N)) for i in range(N)]
print(time.process_time() - t)
"""


def codegen_binary():
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / "feedlin-codegen"
    if not exe.exists():
        sys.exit(f"{exe} not found: build it with `cargo build --release --workspace --bins`")
    return exe


def cpu_of(cmd, timeout):
    """(CPU seconds of the child, wall seconds, CompletedProcess or None on timeout)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, timeout, None
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, time.perf_counter() - t, p


def feedlin(exe, text, name, tmp, timeout):
    f = tmp / f"{name}.toml"
    f.write_text(text)
    cpu, wall, p = cpu_of([str(exe), "report", str(f), "--json"], timeout)
    if p is None:
        return {"cpu": None, "note": f"over {timeout} s"}
    if p.returncode != 0:
        err = next((ln for ln in p.stderr.splitlines() if ln.startswith("error")), p.stderr.strip()[:200])
        return {"cpu": cpu, "note": err}
    ops = {o["function"]: o["after"] for o in json.loads(p.stdout)["operation_counts"]}
    return {"cpu": cpu, "wall": wall, "xdot": ops.get("xdot"), "law": ops.get("b_beta")}


def python_cpu(script, n, timeout):
    try:
        p = subprocess.run([sys.executable, "-c", script, str(n)], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, f"over {timeout} s"
    if p.returncode != 0:
        return None, (p.stderr.strip().splitlines() or ["failed"])[-1]
    return float(p.stdout.split()[-1]), ""


def fmt(x):
    return "-" if x is None else (f"{x:.2f} s" if x < 100 else f"{x:.0f} s")


def main():
    args = sys.argv[1:]
    out_png = args[0]
    opt = {args[i]: args[i + 1] for i in range(1, len(args) - 1, 2)}
    carts = [int(x) for x in opt.get("--cart", "2,4,8,16,32").split(",")]
    arms = [int(x) for x in opt.get("--arm", "2,4,6,8,10").split(",")]
    timeout = float(opt.get("--timeout", "600"))
    if "--replot" in opt:
        data = json.loads(Path(opt["--replot"]).read_text())
        rows = [(r["n"], r["feedlin"], r["sympy"], r["sympy_note"], r["symengine"], r["symengine_note"]) for r in data["cart"]]
        plot(out_png, rows, [(r["n"], r["feedlin"]) for r in data["arm"]])
        return
    exe = codegen_binary()
    try:
        import symengine  # noqa: F401
        have_se = True
    except ImportError:
        have_se = False
    tmp = Path(tempfile.mkdtemp(prefix="feedlin-mech-bench-"))
    rows = []
    for n in carts:
        fl = feedlin(exe, pendulum_cart.spec(n, "components"), f"cart{n}", tmp, timeout)
        sp, sp_note = python_cpu(SYMPY, n, timeout)
        se_, se_note = python_cpu(SYMENGINE, n, timeout) if have_se else (None, "not installed")
        rows.append((n, fl, sp, sp_note, se_, se_note))
        print(f"cart n={n}: feedlin {fmt(fl['cpu'])} {fl.get('note', '')} sympy {fmt(sp)} {sp_note} symengine {fmt(se_)} {se_note}", file=sys.stderr)
    arm_rows = []
    for n in arms:
        fl = feedlin(exe, nlink_arm.links(n, "components"), f"arm{n}", tmp, timeout)
        arm_rows.append((n, fl))
        print(f"arm n={n}: feedlin {fmt(fl['cpu'])} {fl.get('note', '')}", file=sys.stderr)
    print("n-link pendulum on a cart (T from velocity components; one force, cart position the output), CPU seconds:\n")
    print("| n | feedlin: complete generation | xdot ops | SymPy 1.x Kane (n_link_pendulum_on_cart) | SymEngine Lagrange (M, forcing) |")
    print("|---|---|---|---|---|")
    for n, fl, sp, spn, se_, sen in rows:
        print(f"| {n} | {fmt(fl['cpu'])}{' ' + fl['note'] if fl.get('note') else ''} | {fl.get('xdot', '-')} | {fmt(sp)}{' ' + spn if spn else ''} | {fmt(se_)}{' ' + sen if sen else ''} |")
    print("\nPublished for the same family (other machines):")
    for text, _, _ in PUBLISHED:
        print(f"- {text}")
    print("\nPlanar arm with distinct links, T from centre-of-mass velocity components, feedlin complete generation:\n")
    print("| n | CPU | xdot ops | b_beta ops |")
    print("|---|---|---|---|")
    for n, fl in arm_rows:
        print(f"| {n} | {fmt(fl['cpu'])}{' ' + fl['note'] if fl.get('note') else ''} | {fl.get('xdot', '-')} | {fl.get('law', '-')} |")
    Path(out_png).with_suffix(".json").write_text(json.dumps({"timeout": timeout, "cart": [
        {"n": n, "feedlin": fl, "sympy": sp, "sympy_note": spn, "symengine": se_, "symengine_note": sen} for n, fl, sp, spn, se_, sen in rows],
        "arm": [{"n": n, "feedlin": fl} for n, fl in arm_rows]}, indent=1) + "\n")
    plot(out_png, rows, arm_rows)


def plot(out_png, rows, arm_rows):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib not installed: no figure)", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(7.5, 5))
    def series(xs, ys, label, style):
        pts = [(x, y) for x, y in zip(xs, ys) if y is not None]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=label)
    series([r[0] for r in rows], [r[1]["cpu"] if not r[1].get("note") else None for r in rows], "feedlin, pendulum on cart: complete generation", "o-")
    series([r[0] for r in rows], [r[2] for r in rows], "SymPy Kane: equations of motion only", "s-")
    series([r[0] for r in rows], [r[4] for r in rows], "SymEngine Lagrange: M and forcing only", "^-")
    series([r[0] for r in arm_rows], [r[1]["cpu"] if not r[1].get("note") else None for r in arm_rows], "feedlin, arm with distinct links from components", "d-")
    pydy = [(n, s) for text, n, s in PUBLISHED if "PyDy" in text]
    ax.plot([p[0] for p in pydy], [p[1] for p in pydy], "rx", markersize=10, label="PyDy codegen + symbolic solve, published (issue 536)")
    se_pub = [(n, s) for text, n, s in PUBLISHED if "SymEngine" in text]
    ax.plot([p[0] for p in se_pub], [p[1] for p in se_pub], "k*", markersize=11, label="SymEngine derivation, published (SymPy PR 11002)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ticks = sorted({r[0] for r in rows} | {r[0] for r in arm_rows} | {n for _, n, _ in PUBLISHED})
    ax.set_xticks(ticks)
    ax.set_xticklabels([str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_xlabel("n (links)")
    ax.set_ylabel("CPU seconds")
    ax.set_title("Deriving n-link mechanisms (one run, 2-core machine; published points: other machines)", fontsize=9)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)


if __name__ == "__main__":
    main()
