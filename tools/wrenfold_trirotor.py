#!/usr/bin/env python3
"""wrenfold derivation of a feedlin spec's plant b, beta and full-system b_f, beta_f, generated to Rust (and C++), a peer of the side-by-side benchmark.

Usage:
    python3 wrenfold_trirotor.py SPEC.toml OUT_DIR

Derives the kernels with wrenfold's symbolic engine from the spec text (tools/peer_spec.py: Lie derivatives by `diff`, as
tools/casadi_trirotor.py does with CasADi) and writes with wrenfold's own code generators (its CSE, its operation order):

    OUT_DIR/wrenfold_kernels.rs    RustGenerator output plus extern "C" wrappers wf_plant_bb(x, p, b, beta) and
                                   wf_full_bb(x, xa, p, b, beta) (pointers to doubles, beta row-major, parameters in spec order)
    OUT_DIR/wrenfold_kernels.cpp   CppGenerator output plus extern "C" wfc_plant_bb / wfc_full_bb with the same signatures
    OUT_DIR/wrenfold_ops.json      wrenfold's operation counts, relative degrees, version and derivation time

The spans the generated code reads and writes are minimal row-major pointer views defined here (the Rust trait names of
the wrenfold_traits crate, the C++ wf::make_input_span / make_output_span), so neither needs wrenfold's runtime package.
"""

import json
import re
import sys
import time
from pathlib import Path
from typing import Annotated

import wrenfold
from wrenfold import code_generation as cg
from wrenfold import sym
from wrenfold import type_annotations as ta

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peer_spec  # noqa: E402

FUNCS = {
    "sin": sym.sin, "cos": sym.cos, "tan": sym.tan, "exp": sym.exp, "log": sym.log,
    "sqrt": sym.sqrt, "atan": sym.atan, "sinh": sym.sinh, "cosh": sym.cosh, "tanh": sym.tanh,
}


def is_zero(e):
    if isinstance(e, (int, float)):
        return e == 0
    return e.is_identical_to(sym.zero)


BACKEND = peer_spec.Deriver(
    diff=lambda e, s: sym.zero if isinstance(e, (int, float)) else e.diff(s),
    is_zero=is_zero,
    subs=lambda e, s, v: e if isinstance(e, (int, float)) else e.subs(s, v),
    funcs=FUNCS,
)

RUST_SPANS = """
/// Row-major pointer views with the trait names wrenfold's Rust output expects (the wrenfold_traits crate's, minimal).
pub mod wrenfold_traits {
    pub trait Span2D<const R: usize, const C: usize> {
        type ValueType;
        fn get(&self, i: usize, j: usize) -> Self::ValueType;
    }
    pub trait OutputSpan2D<const R: usize, const C: usize> {
        type ValueType;
        fn set(&mut self, i: usize, j: usize, v: Self::ValueType);
    }
    pub struct In<const R: usize, const C: usize>(pub *const f64);
    pub struct Out<const R: usize, const C: usize>(pub *mut f64);
    impl<const R: usize, const C: usize> Span2D<R, C> for In<R, C> {
        type ValueType = f64;
        #[inline(always)]
        fn get(&self, i: usize, j: usize) -> f64 {
            unsafe { *self.0.add(i * C + j) }
        }
    }
    impl<const R: usize, const C: usize> OutputSpan2D<R, C> for Out<R, C> {
        type ValueType = f64;
        #[inline(always)]
        fn set(&mut self, i: usize, j: usize, v: f64) {
            unsafe { *self.0.add(i * C + j) = v }
        }
    }
}
use wrenfold_traits::{In, Out};
"""

CPP_SPANS = """
#include <cmath>
#include <cstdint>
// Row-major pointer views with the names wrenfold's C++ output expects (minimal, instead of wrenfold's runtime headers).
namespace wf {
template <int R, int C> struct in_span { const double* p; double operator()(int i, int j) const { return p[i * C + j]; } };
template <int R, int C> struct out_span { double* p; double& operator()(int i, int j) const { return p[i * C + j]; } };
template <int R, int C> in_span<R, C> make_input_span(const double* p) { return {p}; }
template <int R, int C> out_span<R, C> make_output_span(double* p) { return {p}; }
}  // namespace wf
"""


def vec(n):
    return Annotated[sym.MatrixExpr, ta.Shape(rows=n, cols=1)]


def main():
    spec_path, out = Path(sys.argv[1]), Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    _, n = peer_spec.load(spec_path)
    nx, na, np_ = len(n["states"]), len(n["astates"]), len(n["params"])
    t0 = time.perf_counter()
    info = {}

    def symbols(x, xa, p):
        s = {}
        for k, name in enumerate(n["states"]):
            s[name] = x[k]
        for k, name in enumerate(n["astates"]):
            s[name] = xa[k] if xa is not None else sym.symbols(name)
        for k, name in enumerate(n["params"]):
            s[name] = p[k]
        for name in n["inputs"] + n["ainputs"]:
            s[name] = sym.symbols(name)
        return s

    def outputs(b, beta):
        m = len(b)
        return [
            cg.OutputArg(sym.vector(*b), name="b"),
            cg.OutputArg(sym.matrix([[beta[i][j] for j in range(m)] for i in range(m)]), name="beta"),
        ]

    def plant_bb(x: vec(nx), p: vec(np_)):
        (b, beta, r), _, _ = peer_spec.derive(spec_path, symbols(x, None, p), BACKEND)
        info["relative_degrees"] = r
        return outputs(b, beta)

    def full_bb(x: vec(nx), xa: vec(na), p: vec(np_)):
        _, (b, beta, r), _ = peer_spec.derive(spec_path, symbols(x, xa, p), BACKEND)
        info["full_relative_degrees"] = r
        return outputs(b, beta)

    rust, cpp, ops = [], [], {}
    for fn in (plant_bb, full_bb):
        ast = cg.transpile(cg.create_function_description(fn))
        rust.append(cg.RustGenerator().generate(ast))
        cpp.append(cg.CppGenerator().generate(ast))
        m = re.search(r"// total: (\d+)", rust[-1])
        ops[fn.__name__] = int(m.group(1)) if m else None
    derive_s = time.perf_counter() - t0
    m = 6
    wrappers_rs = f"""
#[no_mangle]
pub extern "C" fn wf_plant_bb(x: *const f64, p: *const f64, b: *mut f64, beta: *mut f64) {{
    plant_bb(&In::<{nx}, 1>(x), &In::<{np_}, 1>(p), &mut Out::<{m}, 1>(b), &mut Out::<{m}, {m}>(beta))
}}
#[no_mangle]
pub extern "C" fn wf_full_bb(x: *const f64, xa: *const f64, p: *const f64, b: *mut f64, beta: *mut f64) {{
    full_bb(&In::<{nx}, 1>(x), &In::<{na}, 1>(xa), &In::<{np_}, 1>(p), &mut Out::<{m}, 1>(b), &mut Out::<{m}, {m}>(beta))
}}
"""
    (out / "wrenfold_kernels.rs").write_text(
        "// Generated by tools/wrenfold_trirotor.py (wrenfold " + wrenfold.__version__ + "); not committed.\n"
        + "#![allow(clippy::all)]\n" + RUST_SPANS + "\n".join(rust) + wrappers_rs
    )
    wrappers_cpp = """
extern "C" void wfc_plant_bb(const double* x, const double* p, double* b, double* beta) { plant_bb<double>(x, p, b, beta); }
extern "C" void wfc_full_bb(const double* x, const double* xa, const double* p, double* b, double* beta) {
  full_bb<double>(x, xa, p, b, beta);
}
"""
    (out / "wrenfold_kernels.cpp").write_text(
        "// Generated by tools/wrenfold_trirotor.py (wrenfold " + wrenfold.__version__ + "); not committed.\n"
        + CPP_SPANS + "\n".join(cpp) + wrappers_cpp
    )
    info.update({"plant_bb_ops": ops["plant_bb"], "full_bb_ops": ops["full_bb"],
                 "wrenfold_version": wrenfold.__version__, "derive_and_generate_s": round(derive_s, 2)})
    (out / "wrenfold_ops.json").write_text(json.dumps(info, indent=1) + "\n")
    print(json.dumps(info))


if __name__ == "__main__":
    main()
