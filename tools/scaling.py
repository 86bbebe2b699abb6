#!/usr/bin/env python3
"""Scaling study (issue 8): a family of generated specs, a chain of n coupled pendula each driven through a first-order motor with a
nonlinear drive (2n plant states, n inputs, n actuator states), for n = 2, 4, 8, 16, 32.

For each n: generator wall time (`feedlin-codegen emit`, best of 3, process start included), emitted operation count of the
classical law's full_b_beta (`feedlin-codegen report --json`), and ns per `full_law` call (the emitted modules compiled into a
scratch crate whose only dependency is nalgebra). Prints a Markdown table and the fitted log-log exponents, writes an SVG plot.

Usage: python3 tools/scaling.py OUT.svg [N ...]     (needs cargo; run from the repository root)
       python3 tools/scaling.py --arm OUT.svg [N ...] the planar n-link arm from its energies (tools/nlink_arm.py, issue 19): generator
                                                     time, b_beta operations and ns per plant `law` call
The specs and the scratch crate live in a temporary directory; nothing is added to models/.
"""

import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def spec(n):
    """n pendula on a line, neighbours coupled by nonlinear torsion springs k sin(th_j - th_i); motor i has speed w_i, w_i' = (v_i - w_i)/tau, and drives tau_i = km w_i (1 + e w_i^2)."""
    out = [f'doc = "Chain of {n} coupled pendula, each driven through a first-order motor with a cubic drive (scaling study, generated)"', "",
           "[parameters]", "g = 9.81", "l = 0.5", "m = 0.2", "c = 0.1", "k = 0.8", "km = 0.05", "e = 0.01", "tau = 0.05", "", "[states]"]
    for i in range(n):
        out += [f'th{i} = "angle {i} [rad]"', f'om{i} = "rate {i} [rad/s]"']
    out += ["", "[inputs]"] + [f'u{i} = "torque {i} [N m]"' for i in range(n)]
    out += ["", "[dynamics]"]
    for i in range(n):
        coupling = "".join(f" + k*sin(th{j} - th{i})" for j in (i - 1, i + 1) if 0 <= j < n)
        out += [f'th{i} = "om{i}"', f'om{i} = "-g/l*sin(th{i}) - c*om{i}{coupling} + u{i}/(m*l^2)"']
    out += ["", "[outputs]"] + [f'y{i} = "th{i}"' for i in range(n)]
    out += ["", "[actuators.states]"] + [f'w{i} = "motor {i} state"' for i in range(n)]
    out += ["", "[actuators.inputs]"] + [f'v{i} = "motor {i} command"' for i in range(n)]
    out += ["", "[actuators.dynamics]"] + [f'w{i} = "(v{i} - w{i})/tau"' for i in range(n)]
    out += ["", "[actuators.drive]"] + [f'u{i} = "km*w{i}*(1 + e*w{i}^2)"' for i in range(n)]
    return "\n".join(out) + "\n"


# The family measured: (spec of n, function timed, its call, operation count read, x-axis label).
ARM = "--arm" in sys.argv


def family(n):
    if ARM:
        sys.path.insert(0, str(ROOT / "tools"))
        import nlink_arm
        # SCALING_INVERSE=explicit|implicit forces how q'' is formed (default: the generator's choice), to measure both ways.
        return nlink_arm.spec(n, os.environ.get("SCALING_INVERSE"))
    return spec(n)


TIMED = "law" if ARM else "full_law"
CALL = "md::law(black_box(x), &p, v)" if ARM else "md::full_law(black_box(x), xa, &p, v)"
OPS = "b_beta" if ARM else "full_b_beta"
XLABEL = "n (links; 2n states, n torques), log scale" if ARM else "n (pendula; 2n plant states, n inputs, n actuators), log scale"


def codegen(*args):
    return subprocess.run(["cargo", "run", "--quiet", "--release", "-p", "feedlin-codegen", "--", *args],
                          cwd=ROOT, check=True, capture_output=True, text=True)


def generator_binary():
    """Builds feedlin-codegen once and returns its path, so timings do not include cargo."""
    subprocess.run(["cargo", "build", "--quiet", "--release", "-p", "feedlin-codegen"], cwd=ROOT, check=True)
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target / "release" / "feedlin-codegen"


def scratch_crate(tmp, names):
    """A crate holding the emitted modules (standalone output: each carries its own error type and solve, so nalgebra is the only dependency)."""
    crate = tmp / "scratch"
    (crate / "src").mkdir(parents=True)
    # Standalone files are modules of their own (their inner attributes allow the spec's names), so they are declared, not included.
    mods = "".join(f'#[path = "{tmp}/gen/{n}.rs"]\npub mod {n};\n' for n in names)
    (crate / "src/lib.rs").write_text("#![allow(dead_code)]\n" + mods)
    bench = ["use std::hint::black_box;", "use std::time::Instant;", "fn main() {"]
    for n in names:
        bench.append(f"""    {{
        use scratch::{n} as md;
        let p = md::Params::default();
        let mut s: u64 = 7;
        let mut r = move || {{ s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((s >> 11) as f64) / ((1u64 << 53) as f64) }};
        let states: Vec<_> = (0..64).map(|_| (
            nalgebra::SVector::<f64, {{ md::NX }}>::from_fn(|_, _| r() - 0.5),
            nalgebra::SVector::<f64, {{ md::NA }}>::from_fn(|_, _| 0.5 + r()),
            nalgebra::SVector::<f64, {{ md::NU }}>::from_fn(|_, _| r() - 0.5))).collect();
        let mut best = f64::INFINITY;
        let mut rounds = vec![];
        for _ in 0..41 {{
            let t = Instant::now();
            for (x, xa, v) in &states {{ let _ = (black_box(xa), black_box({CALL})); }}
            rounds.push(t.elapsed().as_nanos() as f64 / states.len() as f64);
        }}
        rounds.sort_by(f64::total_cmp);
        best = best.min(rounds[rounds.len() / 2]);
        println!("{n} {{best:.1}}");
    }}""")
    bench.append("}")
    (crate / "src/main.rs").write_text("\n".join(bench) + "\n")
    (crate / "Cargo.toml").write_text('[package]\nname = "scratch"\nversion = "0.0.0"\nedition = "2021"\n\n[dependencies]\nnalgebra = "0.33"\n\n[workspace]\n')
    # The workspace's lock file, so nalgebra resolves to the version already built.
    shutil.copy(ROOT / "Cargo.lock", crate / "Cargo.lock")
    return crate


def fit(xs, ys):
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sum((a - mx) ** 2 for a in lx)


def svg(path, ns, series):
    """Log-log plot of each series (name, values, exponent) against n, normalised to its first value."""
    w, h, m = 560, 380, 60
    allv = [v / vals[0] for _, vals, _ in series for v in vals]
    lo, hi = math.log10(min(allv)), math.log10(max(allv))
    nx0, nx1 = math.log10(ns[0]), math.log10(ns[-1])
    px = lambda n: m + (math.log10(n) - nx0) / (nx1 - nx0) * (w - 2 * m)  # noqa: E731
    py = lambda v: h - m - (math.log10(v) - lo) / (hi - lo) * (h - 2 * m)  # noqa: E731
    colors = ["#1f77b4", "#d62728", "#2ca02c"]
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
           f'<rect width="{w}" height="{h}" fill="white"/>',
           f'<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="black"/>',
           f'<line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="black"/>',
           f'<text x="{w / 2}" y="{h - 20}" text-anchor="middle">{XLABEL}</text>',
           f'<text x="16" y="{h / 2}" transform="rotate(-90 16 {h / 2})" text-anchor="middle">relative to n = {ns[0]}, log scale</text>']
    for n in ns:
        out.append(f'<text x="{px(n)}" y="{h - m + 16}" text-anchor="middle">{n}</text>')
    for e in range(math.floor(lo), math.ceil(hi) + 1):
        if lo <= e <= hi:
            out.append(f'<text x="{m - 6}" y="{py(10 ** e) + 4}" text-anchor="end">1e{e}</text>')
    for k, (name, vals, expo) in enumerate(series):
        pts = " ".join(f"{px(n):.1f},{py(v / vals[0]):.1f}" for n, v in zip(ns, vals))
        out.append(f'<polyline points="{pts}" fill="none" stroke="{colors[k]}" stroke-width="2"/>')
        for n, v in zip(ns, vals):
            out.append(f'<circle cx="{px(n):.1f}" cy="{py(v / vals[0]):.1f}" r="3" fill="{colors[k]}"/>')
        out.append(f'<text x="{m + 10}" y="{m + 16 * k}" fill="{colors[k]}">{name}: slope {expo:.2f}</text>')
    out.append("</svg>")
    Path(path).write_text("\n".join(out) + "\n")


def main():
    args = [a for a in sys.argv[1:] if a != "--arm"]
    out_svg = args[0]
    ns = [int(a) for a in args[1:]] or ([2, 3, 4, 6, 8] if ARM else [2, 4, 8, 16, 32])
    exe = generator_binary()
    tmp = Path(tempfile.mkdtemp(prefix="feedlin-scaling-"))
    try:
        (tmp / "gen").mkdir()
        gen_ms, ops = [], []
        for n in ns:
            f = tmp / f"chain{n}.toml"
            f.write_text(family(n))
            best = math.inf
            for _ in range(3):
                t = time.perf_counter()
                subprocess.run([exe, "emit", str(f), "--standalone", "--out-dir", str(tmp / "gen")], check=True, capture_output=True)
                best = min(best, time.perf_counter() - t)
            gen_ms.append(best * 1e3)
            rep = json.loads(subprocess.run([exe, "report", str(f), "--json"], check=True, capture_output=True, text=True).stdout)
            ops.append(next(o["after"] for o in rep["operation_counts"] if o["function"] == OPS))
        names = [f"chain{n}" for n in ns]
        crate = scratch_crate(tmp, names)
        env = dict(os.environ)
        t = time.perf_counter()
        subprocess.run(["cargo", "build", "--quiet", "--release"], cwd=crate, check=True, env=env)
        build_s = time.perf_counter() - t
        target = Path(env.get("CARGO_TARGET_DIR", crate / "target"))
        run = subprocess.run([target / "release" / "scratch"], check=True, capture_output=True, text=True).stdout
        law_ns = [float(line.split()[1]) for line in run.strip().splitlines()]
        print(f"| n | plant states | generate ms | {OPS} ops | {TIMED} ns |")
        print("|---|---|---|---|---|")
        for n, g, o, l in zip(ns, gen_ms, ops, law_ns):
            print(f"| {n} | {2 * n} | {g:.0f} | {o} | {l:.0f} |")
        series = [("generator time", gen_ms, fit(ns, gen_ms)), (f"{OPS} ops", ops, fit(ns, ops)), (f"{TIMED} ns", law_ns, fit(ns, law_ns))]
        for name, _, e in series:
            print(f"fitted exponent ({name} ~ n^k): k = {e:.2f}")
        print(f"(scratch crate with all {len(ns)} modules compiled in {build_s:.1f} s)")
        svg(out_svg, ns, series)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
