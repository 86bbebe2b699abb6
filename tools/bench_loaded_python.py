#!/usr/bin/env python3
"""From Python, the tri-rotor's b, beta on one batch of states: loaded at run time, compiled in, and CasADi's evaluator, side by side.

Usage:
    python3 tools/bench_loaded_python.py [--n 100000] [--repeats 7]

Needs `pip install ./python casadi numpy`. The loaded model is `feedlin.load("models/trirotor.toml")` (the spec generated in this
process, its functions compiled to machine code at load time; loaded a second time with `FEEDLIN_JIT=0` for the instruction-list
interpreter's rows), the compiled one `feedlin.model("trirotor")`; both called as
`m.b_beta(X)` on the same (N, 12) array, on all cores and on one thread. CasADi's side is the SX function `plant_bb(x, p)` of
tools/casadi_trirotor.py (the CasADi model of the tri-rotor the other CasADi comparisons use) called through `f.map(N)` (serial,
its virtual machine) and `f.map(N, "thread", CORES)`, numpy in and out. The three results are checked to agree first (loaded
against compiled to 1e-12 relative, CasADi to 1e-9). Every cell is timed once per round, round-robin, so the machine's load falls
on all of them alike; the table shows each cell's best round.
"""

import argparse
import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def vs_casadi():
    """python/bench/vs_casadi.py as a module (its CasADi kernel and its flight-like states)."""
    spec = importlib.util.spec_from_file_location("vs_casadi", ROOT / "python" / "bench" / "vs_casadi.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    import casadi as ca
    import feedlin

    bench = vs_casadi()
    n, cores = a.n, os.cpu_count()
    compiled = feedlin.model("trirotor")
    t0 = time.perf_counter()
    loaded = feedlin.load(str(ROOT / "models" / "trirotor.toml"))
    load_s = time.perf_counter() - t0
    os.environ["FEEDLIN_JIT"] = "0"
    interpreted = feedlin.load(str(ROOT / "models" / "trirotor.toml"))
    del os.environ["FEEDLIN_JIT"]
    p = compiled.params()
    x = bench.states(n, np.random.default_rng(7))
    xt = np.ascontiguousarray(x.T)
    f = bench.casadi_kernels()
    serial, threaded = f.map(n), f.map(n, "thread", cores)

    def casadi(fm):
        b, beta = fm(xt, p)
        return b.full(), beta.full()

    b, beta = compiled.b_beta(x)
    lb, lbeta = loaded.b_beta(x)
    ib, ibeta = interpreted.b_beta(x)
    assert np.array_equal(lb, ib) and np.array_equal(lbeta, ibeta), "the JIT differs from the interpreter"
    for want, got in ((b, lb), (beta, lbeta)):
        scale = max(1.0, np.abs(want).max())
        worst = np.abs(got - want).max() / scale
        assert worst <= 1e-12, f"loaded differs from compiled by {worst:.2e} relative"
    cb, cbeta = casadi(serial)
    assert np.allclose(b, cb.T, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(b).max()))
    assert np.allclose(beta.reshape(n, -1), cbeta.T, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(beta).max()))

    cells = [
        ("feedlin compiled `model(\"trirotor\").b_beta(X)`, all cores", lambda: compiled.b_beta(x)),
        ("feedlin loaded `load(\"models/trirotor.toml\").b_beta(X)`, all cores", lambda: loaded.b_beta(x)),
        ("feedlin compiled, `threads=1`", lambda: compiled.b_beta(x, threads=1)),
        ("feedlin loaded, `threads=1`", lambda: loaded.b_beta(x, threads=1)),
        ("feedlin loaded, interpreter (`FEEDLIN_JIT=0`), all cores", lambda: interpreted.b_beta(x)),
        ("feedlin loaded, interpreter, `threads=1`", lambda: interpreted.b_beta(x, threads=1)),
        ("CasADi SX `f.map(N)` (one thread)", lambda: casadi(serial)),
        (f"CasADi SX `f.map(N, \"thread\", {cores})`", lambda: casadi(threaded)),
    ]
    for _, call in cells:
        call()
    best = [float("inf")] * len(cells)
    for _ in range(a.repeats):
        for k, (_, call) in enumerate(cells):
            t = time.perf_counter()
            call()
            best[k] = min(best[k], time.perf_counter() - t)
    load = os.getloadavg()[0]
    print(f"tri-rotor b, beta on N = {n} states from Python, numpy in and out: ms per batch, best of {a.repeats} rounds "
          f"({cores} cores, load average {load:.1f}; CasADi {ca.__version__}; the spec loaded in {load_s:.2f} s)")
    print("| | ms | ns per state |")
    print("|---|---|---|")
    for (label, _), t in zip(cells, best):
        print(f"| {label} | {t * 1e3:.1f} | {t / n * 1e9:.0f} |")
    print(f"| **loaded / compiled**, all cores; one thread | **{best[1] / best[0]:.2f}x**; **{best[3] / best[2]:.2f}x** | |")
    print(f"| **interpreter / compiled**, all cores; one thread | **{best[4] / best[0]:.2f}x**; **{best[5] / best[2]:.2f}x** | |")
    print(f"| **CasADi / loaded**, one thread each; all cores each | **{best[6] / best[3]:.1f}x**; **{best[7] / best[1]:.1f}x** | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
