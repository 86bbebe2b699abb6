#!/usr/bin/env python3
"""Batched throughput of feedlin's tri-rotor b, beta from Python against CasADi's Function.map(N, "thread", 2) on the same states.

Usage:
    python3 python/bench/vs_casadi.py [--sizes 1000,10000,100000] [--repeats 7] [--json FILE]

Needs `pip install ./python casadi numpy`. CasADi's b and beta come from tools/casadi_trirotor.py (the CasADi model of the
tri-rotor that benches/vs_casadi.rs and tools/bench_vs_casadi.sh use): its `plant_bb(x, p) -> (b, beta)` SX function, mapped over
N states with two threads, evaluated by CasADi's virtual machine, and, where gcc exists, the same function generated to C, compiled
with gcc -O3 and loaded with casadi.external (so both of CasADi's ways of evaluating it are shown). feedlin's side is
`feedlin.model("trirotor").b_beta(X)` on an (N, 12) array (all cores, GIL released). Both sides are timed from numpy states to numpy
results (CasADi's DM outputs converted with .full()); each entry is the best of --repeats calls. Before timing, the two results are
checked to agree to 1e-9 relative.
"""

import argparse
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

import feedlin

ROOT = Path(__file__).resolve().parents[2]


def casadi_kernels():
    """plant_bb of tools/casadi_trirotor.py (x, p) -> (b, beta row-major), and the spec's parameter names in order."""
    spec = importlib.util.spec_from_file_location("casadi_trirotor", ROOT / "tools" / "casadi_trirotor.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fns, _ = mod.kernels(ROOT / "models" / "trirotor.toml")
    return next(f for f in fns if f.name() == "plant_bb")


def compiled(f, work):
    """The same function generated to C, gcc -O3, loaded back as a CasADi external; None without gcc."""
    if shutil.which("gcc") is None:
        return None
    cg = ca.CodeGenerator("plant_bb.c", {"with_header": False})
    cg.add(f)
    cg.generate(str(work) + os.sep)
    lib = Path(work) / "libplant_bb.so"
    subprocess.run(["gcc", "-O3", "-fPIC", "-shared", "-o", str(lib), str(Path(work) / "plant_bb.c")], check=True)
    return ca.external("plant_bb", str(lib))


def states(n, rng):
    """Flight-like tri-rotor states in m.state_names order: velocities, body rates, Euler angles below 0.6 rad, positions."""
    x = np.empty((n, 12))
    x[:, 0:3] = rng.uniform(-2, 2, (n, 3))
    x[:, 3:6] = rng.uniform(-1, 1, (n, 3))
    x[:, 6:9] = rng.uniform(-0.6, 0.6, (n, 3))
    x[:, 9:12] = rng.uniform(-3, 3, (n, 3))
    return x


def best(call, repeats):
    """Smallest wall time of `repeats` calls (after one warm-up call)."""
    call()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", help="also write the measurements to this file")
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]

    m = feedlin.model("trirotor")
    assert m.state_names[6:9] == ["phi", "theta", "psi"], m.state_names
    p = m.params()
    f = casadi_kernels()
    assert f.size1_in(1) == m.n_params, "CasADi's parameters are the spec's, in spec order"
    rng = np.random.default_rng(7)
    work = tempfile.mkdtemp(prefix="feedlin-vs-casadi-")
    try:
        fc = compiled(f, work)
        rows = []
        for n in sizes:
            x = states(n, rng)
            xt = np.ascontiguousarray(x.T)
            vm = f.map(n, "thread", 2)
            c_map = fc.map(n, "thread", 2) if fc is not None else None

            def ours():
                return m.b_beta(x)

            def theirs(fm=vm):
                b, beta = fm(xt, p)
                return b.full(), beta.full()

            # Same numbers first: CasADi's beta column k is point k's beta, row-major.
            b, beta = ours()
            cb, cbeta = theirs()
            scale = max(1.0, np.abs(beta).max())
            assert np.allclose(b, cb.T, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(b).max()))
            assert np.allclose(beta.reshape(n, -1), cbeta.T, rtol=1e-9, atol=1e-9 * scale)

            xd, pd = ca.DM(xt), ca.DM(p)
            row = {"n": n, "feedlin": n / best(ours, a.repeats)}
            row["feedlin_1_thread"] = n / best(lambda: m.b_beta(x, threads=1), a.repeats)
            row["casadi_vm"] = n / best(theirs, a.repeats)
            row["casadi_vm_dm"] = n / best(lambda: vm(xd, pd), a.repeats)
            if c_map is not None:
                row["casadi_c"] = n / best(lambda: theirs(c_map), a.repeats)
                row["casadi_c_dm"] = n / best(lambda: c_map(xd, pd), a.repeats)
            rows.append(row)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    cores = os.cpu_count()
    labels = [
        ("feedlin", "feedlin `m.b_beta(X)`, all cores, numpy in and out"),
        ("feedlin_1_thread", "feedlin `m.b_beta(X, threads=1)`"),
        ("casadi_vm", 'CasADi SX `map(N, "thread", 2)`, numpy in and out'),
        ("casadi_vm_dm", "the same, DM in and out (evaluation only)"),
        ("casadi_c", 'CasADi C (gcc -O3, `external`) `map(N, "thread", 2)`, numpy in and out'),
        ("casadi_c_dm", "the same, DM in and out (evaluation only)"),
    ]
    print(f"tri-rotor b, beta on N flight-like states: million points per second (best of {a.repeats}; {cores} cores; CasADi {ca.__version__})")
    print("| | " + " | ".join(f"N = {r['n']}" for r in rows) + " |")
    print("|---|" + "---|" * len(rows))
    for key, label in labels:
        if all(key in r for r in rows):
            print(f"| {label} | " + " | ".join(f"{r[key] / 1e6:.3g}" for r in rows) + " |")
    print("| **feedlin / CasADi SX, numpy in and out** | " + " | ".join(f"**{r['feedlin'] / r['casadi_vm']:.1f}x**" for r in rows) + " |")
    fastest = [max(r[k] for k in ("casadi_vm", "casadi_vm_dm", "casadi_c", "casadi_c_dm") if k in r) for r in rows]
    print("| feedlin / fastest CasADi row | " + " | ".join(f"{r['feedlin'] / f:.1f}x" for r, f in zip(rows, fastest)) + " |")
    if a.json:
        Path(a.json).write_text(json.dumps({"cores": cores, "casadi": ca.__version__, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
