"""Backend-neutral Lie-derivative derivation of a feedlin spec's plant b, beta and full-system b_f, beta_f, for the peers of the side-by-side benchmark.

tools/wrenfold_trirotor.py and tools/symforce_trirotor.py call `derive` with their own CAS's symbols and operations; nothing here
reads feedlin's generated code. The derivation follows the spec text only: definitions substituted in order, f = dynamics at u = 0,
G = d(dynamics)/du, Lie derivatives L_v phi = sum_i d(phi)/d(x_i) v_i, relative degree = the first k with a structurally nonzero
L_g L_f^(k-1) h; the full system is X = [x; x_a], F = [f + G drive(x_a); f_a], G_F = [0; G_a] (as tools/casadi_trirotor.py).
"""

import tomllib
from pathlib import Path


def load(spec_path):
    """The parsed spec and its name lists (parameters, states, inputs, actuator states, actuator inputs)."""
    spec = tomllib.loads(Path(spec_path).read_text())
    act = spec["actuators"]
    names = {
        "params": list(spec.get("parameters", {})),
        "states": list(spec["states"]),
        "inputs": list(spec["inputs"]),
        "astates": list(act["states"]),
        "ainputs": list(act["inputs"]),
    }
    return spec, names


def evaluate(text, env, funcs):
    """A spec expression in the backend's algebra: the spec grammar is Python's with ^ for powers."""
    ns = dict(funcs)
    ns.update(env)
    return eval(text.replace("^", "**"), {"__builtins__": {}}, ns)  # noqa: S307 (specs of this repo)


class Deriver:
    """Lie derivatives with a backend: diff(e, s), is_zero(e), subs(e, s, value) and the spec's functions (sin, cos, ...)."""

    def __init__(self, diff, is_zero, subs, funcs):
        self.diff, self.is_zero, self.subs, self.funcs = diff, is_zero, subs, funcs

    def lie(self, phi, xs, field):
        total = 0
        for xi, vi in zip(xs, field):
            if self.is_zero(vi):
                continue
            d = self.diff(phi, xi)
            if not self.is_zero(d):
                total = total + d * vi
        return total

    def linearise(self, h, xs, field, gcols):
        """b, beta (rows: outputs) and relative degrees of y = h over x' = field + sum_j gcols[j] u_j."""
        b, beta, r = [], [], []
        for hi in h:
            phi = hi
            for k in range(1, len(xs) + 1):
                row = [self.lie(phi, xs, g) for g in gcols]
                if not all(self.is_zero(e) for e in row):
                    b.append(self.lie(phi, xs, field))
                    beta.append(row)
                    r.append(k)
                    break
                phi = self.lie(phi, xs, field)
            else:
                raise SystemExit(f"output {hi} has no relative degree")
        return b, beta, r


def derive(spec_path, sym, backend):
    """Plant (b, beta, r) and full system (b_f, beta_f, r_f) as backend expressions in the symbols `sym` (name -> symbol)."""
    spec, n = load(spec_path)
    act = spec["actuators"]
    f_ = backend.funcs
    env = dict(sym)
    for name, text in spec.get("definitions", {}).items():
        env[name] = evaluate(text, env, f_)
    aenv = dict(env)
    for name, text in act.get("definitions", {}).items():
        aenv[name] = evaluate(text, aenv, f_)
    x = [sym[s] for s in n["states"]]
    xa = [sym[s] for s in n["astates"]]
    u = [sym[s] for s in n["inputs"]]
    ua = [sym[s] for s in n["ainputs"]]

    def at_zero(e, vs):
        for v in vs:
            e = backend.subs(e, v, 0)
        return e

    dyn = [evaluate(spec["dynamics"][s], env, f_) for s in n["states"]]
    f = [at_zero(d, u) for d in dyn]
    G = [[backend.diff(d, uj) for uj in u] for d in dyn]
    h = [evaluate(t, env, f_) for t in spec["outputs"].values()]
    adyn = [evaluate(act["dynamics"][s], aenv, f_) for s in n["astates"]]
    fa = [at_zero(d, ua) for d in adyn]
    Ga = [[backend.diff(d, uj) for uj in ua] for d in adyn]
    drive = [evaluate(act["drive"][s], aenv, f_) for s in n["inputs"]]
    gcols = [[G[i][j] for i in range(len(x))] for j in range(len(u))]
    plant = backend.linearise(h, x, f, gcols)
    xdot = [f[i] + sum(G[i][j] * drive[j] for j in range(len(u)) if not backend.is_zero(G[i][j])) for i in range(len(x))]
    F = xdot + fa
    GF = [[0] * len(x) + [Ga[i][j] for i in range(len(xa))] for j in range(len(ua))]
    full = backend.linearise(h, x + xa, F, GF)
    return plant, full, n
