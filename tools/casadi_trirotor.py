#!/usr/bin/env python3
"""CasADi derivation of a feedlin spec's plant b, beta and full-system b_f, beta_f, generated to C (the side-by-side benchmark's reference).

Usage:
    python3 casadi_trirotor.py SPEC.toml OUT_DIR

Reads the spec (definitions substituted in order, dynamics split into f and G = d(dynamics)/du), builds
CasADi SX expressions, takes Lie derivatives with `jtimes` (forward-mode AD on CasADi's expression graph)
and writes OUT_DIR/casadi_kernels.c with these functions (matrices row-major, parameters in spec order):

    plant_bb(x, p)          -> b (m), beta (m*m)                  y^(r)   = b + beta u
    full_bb(x, xa, p)       -> b_f (m), beta_f (m*m)              y^(r+1) = b_f + beta_f u_a
    two_aux(x, xa, u, p)    -> b_dot (m), beta_dot (m*m), reference (m), reference_jacobian (m*m),
                               act_b (m), act_beta (m*m)           what the two-stage step needs besides
                                                                   plant_bb: x' = f + G d(x_a) inside
and OUT_DIR/casadi_ops.json with CasADi's operation counts (n_instructions minus inputs, outputs and
constants) and relative degrees. The relative degrees are found as in feedlin: the first k with
L_g L_f^(k-1) h not identically zero (here: nonzero at a random point).
"""

import json
import random
import sys
import tomllib
from pathlib import Path

import casadi as ca

FUNCS = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "atan": ca.atan, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh,
}


def evaluate(text, env):
    """A spec expression as SX: the spec grammar is Python's with ^ for powers."""
    ns = dict(FUNCS)
    ns.update(env)
    return eval(text.replace("^", "**"), {"__builtins__": {}}, ns)  # noqa: S307 (specs of this repo)


def lie(e, x, field):
    return ca.jtimes(e, x, field)


def nonzero(e, syms, rng):
    """True when e is not identically zero: a nonzero value at one of a few random points."""
    f = ca.Function("probe", [ca.vertcat(*syms)], [e])
    for _ in range(4):
        val = f([rng.uniform(0.3, 1.5) for _ in syms])
        if abs(float(val)) > 1e-12:
            return True
    return False


def linearise(h, x, field, gcols, syms, rng):
    """b, beta (rows: outputs) and relative degrees of y = h over x' = field + gcols u."""
    b, beta, r = [], [], []
    for hi in h:
        phi = hi
        for k in range(1, x.numel() + 1):
            row = [lie(phi, x, g) for g in gcols]
            if any(nonzero(e, syms, rng) for e in row):
                b.append(lie(phi, x, field))
                beta.append(row)
                r.append(k)
                break
            phi = lie(phi, x, field)
        else:
            raise SystemExit(f"output {hi} has no relative degree")
    return ca.vertcat(*b), ca.vertcat(*[ca.horzcat(*row) for row in beta]), r


def ops(f):
    """Arithmetic operations of a CasADi SX function: instructions minus inputs, outputs and constants."""
    n = 0
    for k in range(f.n_instructions()):
        if f.instruction_id(k) not in (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER):
            n += 1
    return n


def kernels(spec_path):
    """The spec's kernels as CasADi SX functions [plant_bb, full_bb, two_aux] and the relative degrees found ({"relative_degrees": ...}).

    Also used by python/bench/vs_casadi.py, which maps plant_bb over a batch of states."""
    spec = tomllib.loads(Path(spec_path).read_text())
    act = spec["actuators"]
    params = list(spec.get("parameters", {}))
    states, inputs = list(spec["states"]), list(spec["inputs"])
    astates, ainputs = list(act["states"]), list(act["inputs"])
    sym = {n: ca.SX.sym(n) for n in params + states + inputs + astates + ainputs}
    env = dict(sym)
    for name, text in spec.get("definitions", {}).items():
        env[name] = evaluate(text, env)
    aenv = dict(env)
    for name, text in act.get("definitions", {}).items():
        aenv[name] = evaluate(text, aenv)
    x = ca.vertcat(*[sym[n] for n in states])
    xa = ca.vertcat(*[sym[n] for n in astates])
    u = ca.vertcat(*[sym[n] for n in inputs])
    ua = ca.vertcat(*[sym[n] for n in ainputs])
    p = ca.vertcat(*[sym[n] for n in params])
    dyn = ca.vertcat(*[evaluate(spec["dynamics"][n], env) for n in states])
    f = ca.substitute(dyn, u, ca.DM.zeros(u.numel()))
    G = ca.jacobian(dyn, u)
    h = [evaluate(t, env) for t in spec["outputs"].values()]
    adyn = ca.vertcat(*[evaluate(act["dynamics"][n], aenv) for n in astates])
    fa = ca.substitute(adyn, ua, ca.DM.zeros(ua.numel()))
    Ga = ca.jacobian(adyn, ua)
    drive = ca.vertcat(*[evaluate(act["drive"][n], aenv) for n in inputs])
    rng = random.Random(7)
    allsyms = [sym[n] for n in params + states + inputs + astates]
    gcols = [G[:, j] for j in range(len(inputs))]
    b, beta, r = linearise(h, x, f, gcols, allsyms, rng)
    # Augmented system X = [x; x_a], F = [f + G d(x_a); f_a], G_F = [0; G_a].
    X = ca.vertcat(x, xa)
    xdot = f + ca.mtimes(G, drive)
    F = ca.vertcat(xdot, fa)
    GF = [ca.vertcat(ca.DM.zeros(len(states)), Ga[:, j]) for j in range(len(ainputs))]
    bf, betaf, rf = linearise(h, X, F, GF, allsyms, rng)
    # Two-stage extras: directional derivatives along x', reference map and its Jacobian, actuator linearisation.
    b_dot = ca.jtimes(b, x, xdot)
    beta_dot = ca.jtimes(beta, x, xdot)
    ref = ca.vertcat(*[evaluate(t, env) for t in act["reference"].values()])
    ref_jac = ca.jacobian(ref, u)
    ha = [evaluate(t, aenv) for t in act.get("outputs", {n: n for n in astates}).values()]
    ba, betaa, ra = linearise(ha, xa, fa, [Ga[:, j] for j in range(len(ainputs))], allsyms, rng)
    # Row-major and dense: CasADi stores structural zeros sparsely, feedlin's matrices are dense.
    rm = lambda m: ca.densify(ca.reshape(m.T, m.numel(), 1))  # noqa: E731
    fns = [
        ca.Function("plant_bb", [x, p], [ca.densify(b), rm(beta)]),
        ca.Function("full_bb", [x, xa, p], [ca.densify(bf), rm(betaf)]),
        ca.Function("two_aux", [x, xa, u, p],
                    [ca.densify(b_dot), rm(beta_dot), ca.densify(ref), rm(ref_jac), ca.densify(ba), rm(betaa)]),
    ]
    degrees = {"relative_degrees": r, "full_relative_degrees": rf, "actuator_relative_degrees": ra}
    return fns, degrees


def main():
    spec_path, out = Path(sys.argv[1]), Path(sys.argv[2])
    fns, degrees = kernels(spec_path)
    out.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator("casadi_kernels.c", {"with_header": False})
    for fn in fns:
        cg.add(fn)
    cg.generate(str(out) + "/")
    counts = {fn.name(): ops(fn) for fn in fns}
    counts.update(degrees)
    counts["casadi_version"] = ca.__version__
    (out / "casadi_ops.json").write_text(json.dumps(counts, indent=1) + "\n")
    print(json.dumps(counts))


if __name__ == "__main__":
    main()
