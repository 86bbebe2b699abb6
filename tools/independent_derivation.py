#!/usr/bin/env python3
"""Independent SymPy derivation of what `feedlin eval` prints (DESIGN.md sections 1, 3, 4).

Usage:
    python3 independent_derivation.py SPEC.toml POINT.json
    python3 independent_derivation.py SPEC.toml --check-trirotor [--samples 50] [--seed 1]
    python3 independent_derivation.py SPEC.toml --check        # validate only (spec errors)

Everything is derived from the spec text alone: own expression parser (the spec grammar, nothing
more), definitions substituted in order, dynamics split into f and G = d(dynamics)/d(inputs), Lie
derivatives, relative degrees (first k with L_g L_f^(k-1) h nonzero, decided by probing at random
points with 60-digit arithmetic, never by simplify), b, beta, det beta; for actuators the augmented
system F = [f + G d(x_a); f_a], G_F = [0; G_a], its b_f, beta_f, and where every full degree is the
plant degree plus one N = dd/dx_a, C1 = (db/dx) G + sum_j (dbeta/dx_j) x'_j, C2 = (db/dx) f + beta N f_a,
self-checked (b_f = C1 u + C2 with u = d(x_a), beta_f = beta N G_a) before anything is printed.

A dynamic extension ([extension] table, or --extension INPUT=K) prolongs inputs by integrators before anything is derived, so the
extended system (states x then the compensator chains, the generator's order and names) is checked like any other.

Spec errors go to stderr as `error: ...` followed by `  --> PATH:LINE:COL`, exit status 1.
A failed self-check exits with status 3. Needs only sympy (and its mpmath) and Python >= 3.11.
"""

import argparse
import json
import math
import random
import re
import sys
import time
import tomllib
from fractions import Fraction
from pathlib import Path

import mpmath
import sympy as sp

FUNCS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "exp": sp.exp, "log": sp.log,
    "sqrt": sp.sqrt, "atan": sp.atan, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
}
PROBE_DPS = 60
ZERO_ABS = mpmath.mpf("1e-30")


class SpecError(Exception):
    def __init__(self, msg, line=None, col=None, note=None):
        super().__init__(msg)
        self.msg, self.line, self.col, self.note = msg, line, col, note


class SelfCheckError(Exception):
    pass


# ---------------------------------------------------------------- locating entries in the text

class Locator:
    """Maps (table, key) to the line and column of the entry in the TOML text (1-based)."""

    HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\s\"-]+?)\s*\]\s*(#.*)?$")
    KEY = re.compile(r"^\s*(\"?)([A-Za-z0-9_-]+)\1\s*=")

    def __init__(self, text):
        self.lines = text.splitlines()
        self.headers = {}
        self.entries = {}
        table = ""
        for no, raw in enumerate(self.lines, 1):
            m = self.HEADER.match(raw)
            if m:
                table = ".".join(p.strip().strip('"') for p in m.group(1).split("."))
                self.headers.setdefault(table, no)
                continue
            m = self.KEY.match(raw)
            if m:
                self.entries.setdefault((table, m.group(2)), no)

    def header(self, table):
        no = self.headers.get(table)
        return (no, 1) if no else (None, None)

    def entry(self, table, key):
        no = self.entries.get((table, key))
        if no is None:
            return self.header(table)
        raw = self.lines[no - 1]
        return no, len(raw) - len(raw.lstrip()) + 1

    def value_col(self, table, key, offset):
        """Column of character `offset` inside the string value of an entry."""
        no = self.entries.get((table, key))
        if no is None:
            return self.header(table)
        raw = self.lines[no - 1]
        eq = raw.index("=")
        q = min([i for i in (raw.find('"', eq), raw.find("'", eq)) if i >= 0], default=eq)
        return no, q + 2 + offset


# ---------------------------------------------------------------- expression parser

TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<id>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>[-+*/^(),]))"
)


class Parser:
    """Recursive descent over: numbers, names, + - * / ^ (right associative, binds tighter than
    unary minus: -x^2 = -(x^2)), parentheses, and the ten functions of DESIGN.md section 3."""

    def __init__(self, text, scope, where):
        self.text, self.scope, self.where = text, scope, where
        self.toks = []
        pos = 0
        while pos < len(text):
            if text[pos:].strip() == "":
                break
            m = TOKEN.match(text, pos)
            if not m:
                start = pos + len(text[pos:]) - len(text[pos:].lstrip())
                self.fail(f"syntax error: unexpected character `{text[start]}`", start)
            kind = m.lastgroup
            start = m.start(kind)
            self.toks.append((kind, m.group(kind), start))
            pos = m.end()
        self.toks.append(("end", "", len(text)))
        self.i = 0

    def fail(self, msg, offset, cls=SpecError):
        table, key, loc = self.where
        line, col = loc.value_col(table, key, offset)
        raise SpecError(msg, line, col)

    def peek(self):
        return self.toks[self.i]

    def take(self):
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, op):
        t = self.take()
        if t[1] != op or t[0] != "op":
            what = "end of expression" if t[0] == "end" else f"`{t[1]}`"
            self.fail(f"syntax error: expected `{op}`, found {what}", t[2])

    def parse(self):
        if self.peek()[0] == "end":
            self.fail("syntax error: empty expression", 0)
        e = self.expr()
        t = self.peek()
        if t[0] != "end":
            self.fail(f"syntax error: unexpected `{t[1]}`", t[2])
        return e

    def expr(self):
        e = self.term()
        while self.peek()[1] in ("+", "-") and self.peek()[0] == "op":
            op = self.take()[1]
            r = self.term()
            e = e + r if op == "+" else e - r
        return e

    def term(self):
        e = self.unary()
        while self.peek()[1] in ("*", "/") and self.peek()[0] == "op":
            op = self.take()[1]
            r = self.unary()
            e = e * r if op == "*" else e / r
        return e

    def unary(self):
        t = self.peek()
        if t[0] == "op" and t[1] in ("+", "-"):
            self.take()
            e = self.unary()
            return -e if t[1] == "-" else e
        return self.power()

    def power(self):
        base = self.atom()
        t = self.peek()
        if t[0] == "op" and t[1] == "^":
            self.take()
            return base ** self.unary()
        return base

    def atom(self):
        kind, val, off = self.take()
        if kind == "num":
            fr = Fraction(val)
            return sp.Rational(fr.numerator, fr.denominator)
        if kind == "id":
            if self.peek()[1] == "(" and self.peek()[0] == "op":
                self.take()
                args = [self.expr()]
                while self.peek()[1] == ",":
                    self.take()
                    args.append(self.expr())
                self.expect(")")
                if val not in FUNCS:
                    self.fail(f"function `{val}` has no known derivative (allowed: {', '.join(FUNCS)})", off)
                if len(args) != 1:
                    self.fail(f"function `{val}` takes one argument, got {len(args)}", off)
                return FUNCS[val](args[0])
            if val in FUNCS:
                self.fail(f"syntax error: function `{val}` needs an argument", off)
            if val not in self.scope:
                self.fail(f"unknown symbol `{val}`", off)
            return self.scope[val]
        if kind == "op" and val == "(":
            e = self.expr()
            self.expect(")")
            return e
        what = "end of expression" if kind == "end" else f"`{val}`"
        self.fail(f"syntax error: unexpected {what}", off)


# ---------------------------------------------------------------- numeric probing

def mp_lambdify(args, exprs):
    return sp.lambdify(args, exprs, modules="mpmath", dummify=True)


def probe_values(sym_kinds, defaults, rng):
    """Random mpf values for a probe: states nonzero in +-[0.2, 1.3], parameters perturbed."""
    vals = []
    for s, kind in sym_kinds:
        if kind == "param":
            d = defaults[s]
            v = d * rng.uniform(0.6, 1.4) if d != 0 else rng.uniform(0.1, 1.0)
        else:
            v = rng.choice((-1, 1)) * rng.uniform(0.2, 1.3)
        vals.append(mpmath.mpf(repr(v)))
    return vals


class Prober:
    def __init__(self, sym_kinds, defaults, seed=12345, npoints=5):
        self.sym_kinds = sym_kinds
        self.args = [s for s, _ in sym_kinds]
        rng = random.Random(seed)
        with mpmath.workdps(PROBE_DPS):
            self.points = [probe_values(sym_kinds, defaults, rng) for _ in range(npoints)]

    def values(self, exprs):
        """Evaluate a list of expressions at every probe point; rows that raise are dropped."""
        f = mp_lambdify(self.args, list(exprs))
        out = []
        with mpmath.workdps(PROBE_DPS):
            for p in self.points:
                try:
                    out.append([mpmath.mpmathify(v) for v in f(*p)])
                except (ZeroDivisionError, ValueError, OverflowError):
                    continue
        if not out:
            raise SpecError("could not evaluate expressions at any random probe point")
        return out

    def nonzero(self, exprs):
        """For each expression: True if not identically zero (exact 0 from sympy, or probing)."""
        res = [None if e != 0 else False for e in exprs]
        todo = [i for i, r in enumerate(res) if r is None]
        if todo:
            rows = self.values([exprs[i] for i in todo])
            for k, i in enumerate(todo):
                res[i] = any(abs(row[k]) > ZERO_ABS for row in rows)
        return res


# ---------------------------------------------------------------- spec

def ordered(d, what, loc, table):
    if d is None:
        return {}
    if not isinstance(d, dict):
        line, col = loc.header(table) if loc.header(table)[0] else loc.entry("", table)
        raise SpecError(f"`{table}` must be a table", line, col)
    return d


class Spec:
    def __init__(self, path, extension=None):
        self.extension_override = extension or {}
        self.path = Path(path)
        self.name = self.path.stem
        text = self.path.read_text()
        self.loc = Locator(text)
        try:
            self.data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            m = re.search(r"at line (\d+), column (\d+)", str(e))
            line, col = (int(m.group(1)), int(m.group(2))) if m else (None, None)
            raise SpecError(f"invalid TOML: {str(e).split(' (at line')[0]}", line, col)
        d = self.data
        loc = self.loc
        self.params = ordered(d.get("parameters"), "parameters", loc, "parameters")
        for k, v in self.params.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                line, col = loc.entry("parameters", k)
                raise SpecError(f"parameter `{k}` must be a number", line, col)
        # A mechanics spec ([lagrangian]): the states are the coordinates, then their velocities ([velocities] or <coordinate>_dot).
        self.mechanics = "lagrangian" in d
        if self.mechanics:
            self.coords = list(ordered(d.get("coordinates"), "coordinates", loc, "coordinates"))
            vel = d.get("velocities") or {}
            self.vels = [vel.get(q, f"{q}_dot") for q in self.coords]
            d = dict(d)
            d["states"] = {n: "" for n in self.coords + self.vels}
        self.states = list(ordered(d.get("states"), "states", loc, "states"))
        self.inputs = list(ordered(d.get("inputs"), "inputs", loc, "inputs"))
        self.defs = ordered(d.get("definitions"), "definitions", loc, "definitions")
        self.dyn = ordered(d.get("dynamics"), "dynamics", loc, "dynamics")
        self.outs = ordered(d.get("outputs"), "outputs", loc, "outputs")
        act = d.get("actuators")
        self.has_act = act is not None
        act = act or {}
        self.a_states = list(ordered(act.get("states"), "", loc, "actuators.states"))
        self.a_inputs = list(ordered(act.get("inputs"), "", loc, "actuators.inputs"))
        self.a_defs = ordered(act.get("definitions"), "", loc, "actuators.definitions")
        self.a_dyn = ordered(act.get("dynamics"), "", loc, "actuators.dynamics")
        self.drive = ordered(act.get("drive"), "", loc, "actuators.drive")
        self.a_outs = act.get("outputs")
        self.reference = ordered(act.get("reference"), "", loc, "actuators.reference")
        for table, tab in (("states", None if self.mechanics else d.get("states")), ("inputs", d.get("inputs")),
                           ("actuators.states", act.get("states")), ("actuators.inputs", act.get("inputs"))):
            for k, v in (tab or {}).items():
                if not isinstance(v, str):
                    line, col = loc.entry(table, k)
                    raise SpecError(f"`{table}.{k}` must be a description string", line, col)
        self.check_names()
        self.build()

    def check_names(self):
        seen = {}
        groups = [("parameters", list(self.params)), ("states", self.states), ("inputs", self.inputs),
                  ("definitions", list(self.defs)), ("actuators.states", self.a_states),
                  ("actuators.inputs", self.a_inputs), ("actuators.definitions", list(self.a_defs))]
        for table, names in groups:
            for n in names:
                if n in FUNCS:
                    line, col = self.loc.entry(table, n)
                    raise SpecError(f"name `{n}` is a function name", line, col)
                if n in seen:
                    line, col = self.loc.entry(table, n)
                    pl, _ = self.loc.entry(seen[n], n)
                    raise SpecError(f"duplicate name `{n}` (first defined in [{seen[n]}] at line {pl})", line, col)
                seen[n] = table

    def parse(self, table, key, scope):
        text = (self.data.get("actuators", {}) if table.startswith("actuators.") else self.data)
        text = text[table.split(".")[-1]][key]
        if not isinstance(text, str):
            line, col = self.loc.entry(table, key)
            raise SpecError(f"`{table}.{key}` must be an expression string", line, col)
        return Parser(text, scope, (table, key, self.loc)).parse()

    def build(self):
        loc = self.loc
        S = lambda n: sp.Symbol(n, real=True)
        self.p_syms = {n: S(n) for n in self.params}
        self.x_syms = {n: S(n) for n in self.states}
        self.u_syms = {n: S(n) for n in self.inputs}
        scope = {**self.p_syms, **self.x_syms, **self.u_syms}
        for k in self.defs:
            scope[k] = self.parse("definitions", k, scope)
        if self.mechanics:
            self.dyn = {s: None for s in self.states}
        # dynamics
        for k in self.dyn:
            if k not in self.x_syms:
                line, col = loc.entry("dynamics", k)
                raise SpecError(f"dynamics for unknown state `{k}`", line, col)
        for s in self.states:
            if s not in self.dyn:
                line, col = loc.entry("states", s)
                raise SpecError(f"state `{s}` has no dynamics", line, col)
        if not self.states:
            raise SpecError("spec has no states", *loc.header("states"))
        if self.mechanics:
            self.xdot = self.lagrange_equations(scope)
        else:
            self.xdot = [self.parse("dynamics", s, scope) for s in self.states]
        self.prolong()
        U = list(self.u_syms.values())
        self.X = list(self.x_syms.values())
        self.U = U
        self.G = sp.Matrix([[sp.diff(e, u) for u in U] for e in self.xdot]) if U else sp.zeros(len(self.X), 0)
        zero_u = {u: 0 for u in U}
        self.f = sp.Matrix([e.xreplace(zero_u) for e in self.xdot])
        self.outputs = list(self.outs)
        self.h = [self.parse("outputs", o, {**self.p_syms, **self.x_syms,
                                            **{k: v for k, v in scope.items() if k not in self.u_syms and not v.free_symbols & set(U)}})
                  for o in self.outputs]
        if not self.outputs:
            raise SpecError("spec has no outputs", *loc.header("outputs"))
        if len(self.outputs) != len(self.inputs):
            line, col = loc.header("outputs")
            raise SpecError(f"non-square system: {len(self.outputs)} output(s), {len(self.inputs)} input(s)", line, col)
        self.scope = scope
        if self.has_act:
            self.build_actuators()

    def lagrange_equations(self, scope):
        """x' = (q', q'') by sympy.physics.mechanics' LagrangesMethod on L = T - V with the coordinates as functions of time,
        plus the spec's generalised forces and the Rayleigh dissipation: M q'' = forcing + Q - dD/dq', solved by LU."""
        from sympy.physics.mechanics import LagrangesMethod, dynamicsymbols
        lag = self.data["lagrangian"]
        t = dynamicsymbols._t
        qs = [dynamicsymbols(f"q_{i}") for i in range(len(self.coords))]
        to_time = {}
        for i, (q, v) in enumerate(zip(self.coords, self.vels)):
            to_time[self.x_syms[q]] = qs[i]
            to_time[self.x_syms[v]] = qs[i].diff(t)
        expr = lambda text, key: Parser(text, scope, ("lagrangian", key, self.loc)).parse()
        if "kinetic" in lag:
            kinetic = expr(lag["kinetic"], "kinetic")
        else:
            mm = sp.Matrix([[Parser(e, scope, ("lagrangian", "mass_matrix", self.loc)).parse() for e in row] for row in lag["mass_matrix"]])
            qd = sp.Matrix([self.x_syms[v] for v in self.vels])
            kinetic = (qd.T * mm * qd)[0, 0] / 2
        potential = expr(lag["potential"], "potential") if "potential" in lag else sp.Integer(0)
        dissipation = expr(lag["dissipation"], "dissipation") if "dissipation" in lag else sp.Integer(0)
        L = (kinetic - potential).xreplace(to_time)
        lm = LagrangesMethod(L, qs)
        lm.form_lagranges_equations()
        forces = self.data.get("forces") or {}
        D = dissipation.xreplace(to_time)
        rhs = []
        for i, q in enumerate(self.coords):
            Q = Parser(forces[q], scope, ("forces", q, self.loc)).parse().xreplace(to_time) if q in forces else sp.Integer(0)
            rhs.append(lm.forcing[i] + Q - D.diff(qs[i].diff(t)))
        qdd = lm.mass_matrix.LUsolve(sp.Matrix(rhs))
        back = {}
        for i, (q, v) in enumerate(zip(self.coords, self.vels)):
            back[qs[i].diff(t)] = self.x_syms[v]
        back2 = {qs[i]: self.x_syms[q] for i, q in enumerate(self.coords)}
        acc = [e.subs(back).subs(back2) for e in qdd]
        return [self.x_syms[v] for v in self.vels] + acc

    def prolong(self):
        """Dynamic extension as stated in [extension] (or --extension): input u with k integrators becomes the state u with
        compensator states u_dot, ..., and the new input is its k-th derivative (u_dot, u_ddot, u_d3, ...), the generator's naming.
        The extended state is (x, zeta) with the chains in input order; the new inputs keep the plant inputs' order."""
        ext = dict(self.data.get("extension") or {})
        ext.update(self.extension_override)
        S = lambda n: sp.Symbol(n, real=True)
        deriv = lambda base, l: base if l == 0 else {1: f"{base}_dot", 2: f"{base}_ddot"}.get(l, f"{base}_d{l}")
        new_inputs = {}
        for u, sym in self.u_syms.items():
            k = ext.get(u, 0)
            if isinstance(k, bool) or not isinstance(k, int) or k < 0:
                raise SpecError(f"[extension] entry `{u}` must be a number of integrators", *self.loc.entry("extension", u))
            if k == 0:
                new_inputs[u] = sym
                continue
            chain = [(u, sym)] + [(deriv(u, l), S(deriv(u, l))) for l in range(1, k + 1)]
            for (name, s), (_, nxt) in zip(chain, chain[1:]):
                self.states.append(name)
                self.x_syms[name] = s
                self.xdot.append(nxt)
            new_inputs[chain[-1][0]] = chain[-1][1]
        for u in ext:
            if u not in self.u_syms:
                raise SpecError(f"[extension] entry for `{u}`, which is not a plant input", *self.loc.entry("extension", u))
        self.u_syms = new_inputs
        self.inputs = list(new_inputs)

    def build_actuators(self):
        loc = self.loc
        S = lambda n: sp.Symbol(n, real=True)
        self.xa_syms = {n: S(n) for n in self.a_states}
        self.ua_syms = {n: S(n) for n in self.a_inputs}
        if not self.a_states:
            raise SpecError("actuators without states", *loc.header("actuators.states"))
        scope = {**self.p_syms, **self.xa_syms, **self.ua_syms}
        for k in self.a_defs:
            scope[k] = self.parse("actuators.definitions", k, scope)
        for k in self.a_dyn:
            if k not in self.xa_syms:
                raise SpecError(f"actuator dynamics for unknown actuator state `{k}`", *loc.entry("actuators.dynamics", k))
        for s in self.a_states:
            if s not in self.a_dyn:
                raise SpecError(f"actuator state `{s}` has no dynamics", *loc.entry("actuators.states", s))
        self.xadot = [self.parse("actuators.dynamics", s, scope) for s in self.a_states]
        UA = list(self.ua_syms.values())
        self.XA = list(self.xa_syms.values())
        self.UA = UA
        self.Ga = sp.Matrix([[sp.diff(e, u) for u in UA] for e in self.xadot])
        self.fa = sp.Matrix([e.xreplace({u: 0 for u in UA}) for e in self.xadot])
        # drive: one per plant input
        for k in self.drive:
            if k not in self.u_syms:
                raise SpecError(f"drive entry for unknown plant input `{k}`", *loc.entry("actuators.drive", k))
        for u in self.inputs:
            if u not in self.drive:
                line, col = loc.header("actuators.drive")
                if line is None:
                    line, col = loc.header("actuators.states")
                raise SpecError(f"drive map has no entry for plant input `{u}`", line, col)
        dscope = {k: v for k, v in scope.items() if k not in self.ua_syms and not (v.free_symbols & set(UA))}
        self.d = sp.Matrix([self.parse("actuators.drive", u, dscope) for u in self.inputs])
        # actuator outputs (what the inner loop tracks)
        if self.a_outs is None:
            self.a_out_names = list(self.a_states) if len(self.a_states) == len(self.a_inputs) else []
            self.ya = [self.xa_syms[n] for n in self.a_out_names]
        else:
            self.a_outs = ordered(self.a_outs, "", loc, "actuators.outputs")
            self.a_out_names = list(self.a_outs)
            self.ya = [self.parse("actuators.outputs", k, dscope) for k in self.a_out_names]
        # reference: one per actuator output, expression of plant inputs and parameters
        rscope = {**self.p_syms, **self.u_syms}
        self.ref = {}
        for k in self.reference:
            if k not in self.a_out_names:
                what = "actuator state" if self.a_outs is None else "actuator output"
                raise SpecError(f"reference for unknown {what} `{k}`", *loc.entry("actuators.reference", k))
            self.ref[k] = self.parse("actuators.reference", k, rscope)
        if self.reference:
            for k in self.a_out_names:
                if k not in self.ref:
                    raise SpecError(f"reference has no entry for actuator output `{k}`", *loc.header("actuators.reference"))

    def first_line(self, table, key):
        return self.loc.entry(table, key)


# ---------------------------------------------------------------- derivation

def lie(h, vec, X):
    fs = h.free_symbols
    terms = [sp.diff(h, xi) * vi for xi, vi in zip(X, vec) if xi in fs and vi != 0]
    return sp.Add(*terms)


def check_affine(spec, prober):
    """Second derivatives of the dynamics in the inputs must vanish."""
    for table, names, exprs, U in (("dynamics", spec.states, spec.xdot, spec.U),
                                   ("actuators.dynamics", getattr(spec, "a_states", []),
                                    getattr(spec, "xadot", []), getattr(spec, "UA", []))):
        for n, e in zip(names, exprs):
            second = [sp.diff(e, a, b) for a in U for b in U]
            if any(prober.nonzero(second)):
                raise SpecError(f"dynamics of `{n}` are not affine in the inputs", *spec.loc.value_col(table, n, 0))


def relative_degrees(h, f, G, X, nmax, prober, spec, what):
    """Per output: r, b = L_f^r h, beta row = L_g L_f^(r-1) h."""
    rs, b, beta = [], [], []
    for i, hi in enumerate(h):
        phi = hi
        for k in range(1, nmax + 1):
            row = [lie(phi, G[:, j], X) for j in range(G.shape[1])]
            if any(prober.nonzero(row)):
                rs.append(k)
                beta.append(row)
                b.append(lie(phi, f, X))
                break
            phi = lie(phi, f, X)
        else:
            raise SpecError(f"output `{spec.outputs[i]}` has no relative degree ({what}: "
                            f"L_g L_f^k h is identically zero for k < {nmax})",
                            *spec.loc.entry("outputs", spec.outputs[i]))
    return rs, sp.Matrix(b), sp.Matrix(beta)


def mp_det(rows):
    with mpmath.workdps(PROBE_DPS):
        return mpmath.det(mpmath.matrix(rows)) if rows else mpmath.mpf(1)


class Derivation:
    def __init__(self, spec):
        self.spec = spec
        s = spec
        kinds = [(v, "param") for v in s.p_syms.values()] + [(v, "state") for v in s.X]
        kinds += [(v, "state") for v in s.U]  # inputs too: the affinity check probes G
        if s.has_act:
            kinds += [(v, "state") for v in s.XA] + [(v, "state") for v in s.UA]
        self.defaults = {s.p_syms[k]: float(v) for k, v in s.params.items()}
        self.prober = Prober(kinds, self.defaults)
        check_affine(s, self.prober)
        if s.has_act:
            self.check_reference()
        n, m = len(s.X), len(s.U)
        self.r, self.b, self.beta = relative_degrees(s.h, s.f, s.G, s.X, n, self.prober, s, "plant")
        rows = self.prober.values(list(self.beta))
        dets = [mp_det([r[i * m:(i + 1) * m] for i in range(m)]) for r in rows]
        if all(abs(d) <= ZERO_ABS for d in dets):
            raise SpecError("decoupling matrix is singular for every state", *s.loc.header("outputs"))
        self.full = None
        if s.has_act:
            self.derive_full()

    def check_reference(self):
        s = self.spec
        if not s.ref:
            return
        # reference(drive(x_a)) must give back the actuator outputs; probe at positive actuator
        # states (the inverse may hold on a branch only, e.g. atan for rho_{i+3} > 0).
        rng = random.Random(777)
        args = list(s.p_syms.values()) + s.XA
        sub = dict(zip(s.U, list(s.d)))
        exprs = []
        for k, ya in zip(s.a_out_names, s.ya):
            if k in s.ref:
                exprs.append(s.ref[k].xreplace(sub) - ya)
        fn = mp_lambdify(args, exprs)
        with mpmath.workdps(PROBE_DPS):
            bad = {}
            for _ in range(5):
                pv = [mpmath.mpf(repr(float(s.params[str(p)]))) for p in s.p_syms.values()]
                xv = [mpmath.mpf(repr(rng.uniform(0.2, 1.2))) for _ in s.XA]
                vals = fn(*(pv + xv))
                for k, v in zip([k for k in s.a_out_names if k in s.ref], vals):
                    if abs(v) > mpmath.mpf("1e-25"):
                        bad[k] = v
        if bad:
            k = next(iter(bad))
            raise SpecError(f"reference for `{k}` is not the inverse of the drive map "
                            f"(reference(drive(x_a)) - y_a = {mpmath.nstr(bad[k], 5)} at a random actuator state)",
                            *s.loc.entry("actuators.reference", k))

    def derive_full(self):
        s = self.spec
        n, na, m, ma = len(s.X), len(s.XA), len(s.U), len(s.UA)
        if ma != m:
            raise SpecError(f"non-square full system: {m} output(s), {ma} actuator input(s)",
                            *s.loc.header("actuators.inputs"))
        sub = dict(zip(s.U, list(s.d)))
        xdot_plant = (s.f + s.G * s.d).applyfunc(lambda e: e.xreplace(sub))  # x' = f + G d(x_a)
        self.xprime = xdot_plant
        XF = s.X + s.XA
        F = sp.Matrix(list(xdot_plant) + list(s.fa))
        GF = sp.Matrix.vstack(sp.zeros(n, ma), s.Ga)
        rf, bf, betaf = relative_degrees(s.h, F, GF, XF, n + na, self.prober, s, "full system")
        full = {"r": rf, "b": bf, "beta": betaf, "N": s.d.jacobian(s.XA)}
        if all(a == b + 1 for a, b in zip(rf, self.r)):
            # paper's pieces (eqs. 49-52): b_f = C1 u + C2, beta_f = beta N G_a
            beta_x = self.beta.applyfunc(lambda e: e.xreplace(sub))
            db = self.b.jacobian(s.X)
            C1 = db * s.G
            for j, xj in enumerate(s.X):
                if xdot_plant[j] != 0:
                    C1 += self.beta.diff(xj) * xdot_plant[j]
            C2 = db * s.f + self.beta * full["N"] * s.fa
            full["C1"] = C1.applyfunc(lambda e: e.xreplace(sub))
            full["C2"] = C2.applyfunc(lambda e: e.xreplace(sub))
            full["beta_NGa"] = beta_x * full["N"] * s.Ga
        self.full = full

    # ------------------------------------------------------------ numeric evaluation

    def evaluator(self):
        """One float function of (parameters, states, actuator states) returning every quantity."""
        s = self.spec
        names, exprs = [], []

        def add(name, mat):
            names.append((name, mat.shape))
            exprs.extend(list(mat))

        add("b", self.b)
        add("beta", self.beta)
        if self.full:
            fu = self.full
            add("bf", fu["b"])
            add("betaf", fu["beta"])
            add("N", fu["N"])
            add("u", s.d)
            if "C1" in fu:
                add("C1", fu["C1"])
                add("C2", fu["C2"])
                add("beta_NGa", fu["beta_NGa"])
        args = list(s.p_syms.values()) + s.X + (s.XA if s.has_act else [])
        fn = sp.lambdify(args, exprs, modules="math", dummify=True, cse=True)

        def run(pvals, xvals, xavals):
            flat = fn(*(list(pvals) + list(xvals) + list(xavals)))
            out, k = {}, 0
            for name, (r, c) in names:
                out[name] = [[float(flat[k + i * c + j]) for j in range(c)] for i in range(r)]
                k += r * c
            return out

        return run


def det(rows):
    if not rows:
        return 1.0
    return float(mpmath.det(mpmath.matrix(rows)))


def col(mat):
    return [r[0] for r in mat]


def matmul(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(len(B))) for j in range(len(B[0]))] for i in range(len(A))]


def self_check(vals, tol=1e-8):
    """b_f = C1 u + C2 and beta_f = beta N G_a; returns the worst scaled errors."""
    bf = col(vals["bf"])
    u = col(vals["u"])
    C1, C2 = vals["C1"], col(vals["C2"])
    worst_b = 0.0
    for i in range(len(bf)):
        terms = [C1[i][j] * u[j] for j in range(len(u))] + [C2[i]]
        scale = abs(bf[i]) + sum(abs(t) for t in terms) or 1.0
        worst_b = max(worst_b, abs(bf[i] - sum(terms)) / scale)
    worst_beta = 0.0
    A, B = vals["betaf"], vals["beta_NGa"]
    scale = max(abs(v) for row in A for v in row) or 1.0
    for ra, rb in zip(A, B):
        for a, b in zip(ra, rb):
            worst_beta = max(worst_beta, abs(a - b) / scale)
    if not (worst_b < tol and worst_beta < tol):
        raise SelfCheckError(f"self-check failed: b_f vs C1 u + C2 worst {worst_b:.3e}, "
                             f"beta_f vs beta N G_a worst {worst_beta:.3e}")
    return worst_b, worst_beta


# ---------------------------------------------------------------- points

def read_vector(obj, names, what, defaults=None):
    if obj is None:
        if defaults is not None:
            return [defaults[n] for n in names]
        raise ValueError(f"point has no `{what}`")
    if isinstance(obj, list):
        if len(obj) != len(names):
            raise ValueError(f"`{what}` has {len(obj)} values, the spec has {len(names)}")
        return [float(v) for v in obj]
    if isinstance(obj, dict):
        for k in obj:
            if k not in names:
                raise ValueError(f"unknown name `{k}` in `{what}`")
        out = []
        for n in names:
            if n in obj:
                out.append(float(obj[n]))
            elif defaults is not None:
                out.append(defaults[n])
            else:
                raise ValueError(f"`{what}` has no value for `{n}`")
        return out
    raise ValueError(f"`{what}` must be an object or an array")


def evaluate_point(der, run, point):
    s = der.spec
    for k in point:
        if k not in ("states", "actuator_states", "parameters"):
            raise ValueError(f"unknown key `{k}` in point")
    pv = read_vector(point.get("parameters"), list(s.params), "parameters",
                     {k: float(v) for k, v in s.params.items()})
    xv = read_vector(point.get("states"), s.states, "states")
    xav = read_vector(point.get("actuator_states"), s.a_states, "actuator_states") if s.has_act else []
    if not s.has_act and point.get("actuator_states"):
        raise ValueError("point has `actuator_states` but the spec has no actuators")
    vals = run(pv, xv, xav)
    res = {"model": s.name,
           "plant": {"relative_degrees": der.r, "b": col(vals["b"]), "beta": vals["beta"],
                     "det_beta": det(vals["beta"])}}
    if der.full:
        full = {"relative_degrees": der.full["r"], "b": col(vals["bf"]), "beta": vals["betaf"],
                "det_beta": det(vals["betaf"]), "n": vals["N"]}
        if "C1" in der.full:
            self_check(vals)
            # and at a few random states, so a degenerate point (say w_m = 0) cannot hide a mismatch
            rng = random.Random(99)
            for _ in range(5):
                self_check(run(pv, [rng.uniform(-1.0, 1.0) for _ in xv], [rng.uniform(0.2, 1.2) for _ in xav]))
            full["c1"] = vals["C1"]
            full["c2"] = col(vals["C2"])
        res["full"] = full
    return res, vals


# ---------------------------------------------------------------- tri-rotor check

def check_trirotor(der, run, samples, seed):
    s = der.spec
    need = ["g", "M", "l", "Ix", "Iy", "Iz", "kf", "kt", "tau_m", "tau_s"]
    for k in need:
        if k not in s.params:
            raise SystemExit(f"--check-trirotor: spec has no parameter `{k}`")
    P = {k: float(v) for k, v in s.params.items()}
    pv = [P[k] for k in s.params]
    rng = random.Random(seed)
    worst = {"det_beta": 0.0, "det_beta_f": 0.0, "b_f=C1u+C2": 0.0, "beta_f=beta N G_a": 0.0}
    for _ in range(samples):
        x = {}
        for n in s.states:
            x[n] = rng.uniform(-1.2, 1.2) if n in ("phi", "theta", "psi") else rng.uniform(-2.0, 2.0)
        xa = {}
        for n in s.a_states:
            xa[n] = rng.uniform(1.0, 1500.0) if n.startswith("wm") else rng.uniform(-0.5, 0.5)
        vals = run(pv, [x[n] for n in s.states], [xa[n] for n in s.a_states])
        th = x["theta"]
        d_ref = 27 * P["kf"] ** 6 * P["l"] ** 3 / (4 * P["M"] ** 3 * P["Ix"] * P["Iy"] * P["Iz"] * math.cos(th))
        w3 = (xa["wm1"] * xa["wm2"] * xa["wm3"]) ** 3
        df_ref = -54 * P["kf"] ** 6 * P["l"] ** 3 * w3 / (
            P["M"] ** 3 * P["Ix"] * P["Iy"] * P["Iz"] * P["tau_m"] ** 3 * P["tau_s"] ** 3 * math.cos(th))
        d = det(vals["beta"])
        df = det(vals["betaf"])
        worst["det_beta"] = max(worst["det_beta"], abs(d - d_ref) / abs(d_ref))
        worst["det_beta_f"] = max(worst["det_beta_f"], abs(df - df_ref) / abs(df_ref))
        eb, ebeta = self_check(vals)
        worst["b_f=C1u+C2"] = max(worst["b_f=C1u+C2"], eb)
        worst["beta_f=beta N G_a"] = max(worst["beta_f=beta N G_a"], ebeta)
    return worst


# ---------------------------------------------------------------- main

def render(path, e):
    loc = f"\n  --> {path}:{e.line}:{e.col}" if e.line else f"\n  --> {path}"
    return f"error: {e.msg}{loc}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("spec")
    ap.add_argument("point", nargs="?")
    ap.add_argument("--check", action="store_true", help="validate and derive only, print a summary")
    ap.add_argument("--check-trirotor", action="store_true")
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timing", action="store_true", help="print timings to stderr")
    ap.add_argument("--extension", action="append", default=[], metavar="INPUT=K",
                    help="prolong INPUT by K integrators (as an [extension] entry; e.g. taken from `feedlin-codegen report --json`)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        ext = {}
        for item in a.extension:
            name, _, k = item.partition("=")
            if not k.isdigit():
                ap.error(f"--extension needs INPUT=K, got `{item}`")
            ext[name] = int(k)
        spec = Spec(a.spec, ext)
        der = Derivation(spec)
    except SpecError as e:
        print(render(a.spec, e), file=sys.stderr)
        return 1
    t1 = time.perf_counter()
    if a.check:
        out = {"model": spec.name, "plant_relative_degrees": der.r,
               "zero_dynamics_dim": len(spec.X) - sum(der.r)}
        if der.full:
            out["full_relative_degrees"] = der.full["r"]
            out["full_zero_dynamics_dim"] = len(spec.X) + len(spec.XA) - sum(der.full["r"])
            out["c1_c2"] = "C1" in der.full
        print(json.dumps(out))
        return 0
    run = der.evaluator()
    t2 = time.perf_counter()
    try:
        if a.check_trirotor:
            worst = check_trirotor(der, run, a.samples, a.seed)
            t3 = time.perf_counter()
            print(f"tri-rotor check over {a.samples} random states: plant relative degrees {der.r}, "
                  f"full {der.full['r']}")
            for k, v in worst.items():
                print(f"  worst relative error {k:>18}: {v:.3e}")
            print(f"  time: derivation {t1 - t0:.1f} s, lambdify {t2 - t1:.1f} s, "
                  f"{a.samples} evaluations {t3 - t2:.1f} s")
            ok = worst["det_beta"] < 1e-9 and worst["det_beta_f"] < 1e-9
            if not ok:
                print("FAILED: determinant formulas do not hold", file=sys.stderr)
                return 3
            return 0
        if not a.point:
            ap.error("POINT.json is required (or --check / --check-trirotor)")
        point = json.loads(Path(a.point).read_text())
        res, _ = evaluate_point(der, run, point)
    except SelfCheckError as e:
        print(f"SELF-CHECK FAILED: {e}", file=sys.stderr)
        return 3
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps(res))
    if a.timing:
        print(f"derivation {t1 - t0:.1f} s, lambdify {t2 - t1:.1f} s, eval {time.perf_counter() - t2:.1f} s",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
