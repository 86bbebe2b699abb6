#!/usr/bin/env python3
"""Adversarial spec campaign for `feedlin-codegen check` (issue 11).

Writes several hundred specs into OUT (mutations of models/*.toml plus hand-written classes: overflowing constants, deep nesting,
expansion blow-ups, hostile text, keyword names), then runs the given binary's `check` on each, one at a time, under a 4 GiB address-space
limit and a 30 s timeout, and prints a table: accepted, rejected with exit 1 and a location, and every failure (panic exit 101, signal,
timeout, exit 1 without a `-->` location). Usage: adversarial.py BINARY OUT [--count N] [--seed S] [--only-generate]
"""
import os, random, re, subprocess, sys, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

def base(omega="-g/l*sin(theta) + tau/(m*l^2)", params="m = 1.0\nl = 0.5\ng = 9.81", extra="", output="theta"):
    return (f'doc = "adversarial"\n[parameters]\n{params}\n[states]\ntheta = "angle [rad]"\nomega = "rate"\n[inputs]\ntau = "torque"\n'
            f'{extra}[dynamics]\ntheta = "omega"\nomega = "{omega}"\n[outputs]\ny = "{output}"\n')

def classes():
    c = {}
    for i, k in enumerate(["nan", "inf", "-inf", "1e400"]):
        c[f"param_{i}"] = base(params=f"m = {k}\nl = 0.5\ng = 9.81")
    consts = ["1e400", "1e308*1e308", "exp(exp(100))", "(1/2)^(-5000)", "log(-1)", "10^(10^6)", "2^2^2^2^2^2", "2^2^2^2^2", "sqrt(-1)",
              "1/0", "0/0", "log(0)", "exp(1000)", "1e-400", "1e300*1e300*theta", "(theta+1)^100", "(theta+omega+1)^60", "theta^(10^6)",
              "theta^-1000", "theta^(1/1000000)", "10^(10^6)*theta", "exp(exp(exp(theta)))", "1e308+1e308"]
    for i, k in enumerate(consts):
        c[f"const_{i}"] = base(omega=f"-({k})*sin(theta) + tau")
    for depth in [50, 99, 100, 101, 1000, 10000]:
        c[f"paren_{depth}"] = base(omega="(" * depth + "theta" + ")" * depth + " + tau")
        c[f"minus_{depth}"] = base(omega="-" * depth + "theta + tau")
        c[f"call_{depth}"] = base(omega="sin(" * depth + "theta" + ")" * depth + " + tau")
        c[f"div_{depth}"] = base(omega="theta" + "/2" * depth + " + tau")
        c[f"pow_{depth}"] = base(omega="2^" * depth + "theta + tau")
    for depth in [5, 10, 15, 18, 22, 30]:
        c[f"tan_{depth}"] = base(omega="tan(" * depth + "theta" + ")" * depth + " + tau")
        c[f"tanh_{depth}"] = base(omega="tanh(" * depth + "theta" + ")" * depth + " + tau")
    for depth in [20, 50, 100]:
        c[f"sin_out_{depth}"] = base(output="sin(" * depth + "theta" + ")" * depth)
    for n in [10, 14, 20, 40]:
        defs = "\n".join(['d0 = "theta*omega"'] + [f'd{i} = "d{i-1}*d{i-1} + d{i-1}"' for i in range(1, n)])
        c[f"defs_{n}"] = base(omega=f"-d{n-1} + tau", extra=f"[definitions]\n{defs}\n")
    c["long_sum"] = base(omega="+".join(["theta"] * 30000) + " + tau")
    c["self_params"] = base(params="self = 1.0\nself_ = 2.0\nfn = 3.0\ncrate = 1.5\n_ = 1.0\nSelf = 2.0", omega="-self*self_*fn*crate*_*Self*sin(theta) + tau")
    c["fn"] = base()  # file stem `fn`
    c["self"] = base()
    for i, ch in enumerate(["\\r", "\\u202E", "\\u2066", "\\u0000", "\\u001b[31m", "\\u2028", "\\u0085", "\\uFEFF"]):
        c[f"text_{i}"] = base().replace('"angle [rad]"', f'"angle{ch} [rad]"')
        c[f"doc_{i}"] = base().replace('doc = "adversarial"', f'doc = "adv{ch}ersarial"')
    c["output_name"] = base().replace('y = "theta"', '"y z" = "theta"')
    c["many_states"] = "".join([
        '[parameters]\nk = 1.0\n[states]\n', "".join(f'x{i} = "s"\n' for i in range(300)), '[inputs]\nu = "in"\n[dynamics]\n',
        "".join(f'x{i} = "x{i+1}"\n' for i in range(299)), 'x299 = "u"\n[outputs]\ny = "x0"\n'])
    c["many_outputs"] = "".join([
        '[states]\n', "".join(f'x{i} = "s"\n' for i in range(40)), '[inputs]\n', "".join(f'u{i} = "in"\n' for i in range(40)), '[dynamics]\n',
        "".join(f'x{i} = "sin(x{(i+1)%40})*u{i} + cos(x{i})*u{(i+1)%40}"\n' for i in range(40)), '[outputs]\n', "".join(f'y{i} = "x{i}"\n' for i in range(40))])
    return c

TOKENS = ["nan", "inf", "1e400", "1e308*1e308", "exp(exp(100))", "(1/2)^(-5000)", "log(-1)", "10^(10^6)", "2^2^2^2^2^2", "^1000", "/0",
          "self", "fn", "\\r", "\\u202E", "tan(tan(tan(", "sin(", ")", "(", "^", "-", "*", "/", "atan2(", "abs(", "1e-400", "+tau*tau", "*tau"]

def mutate(text, rng):
    b = text
    for _ in range(rng.randint(1, 4)):
        r = rng.random()
        spots = [m.end() for m in re.finditer(r'= "', b)] or [0]
        if r < 0.55:
            at = rng.choice(spots) if rng.random() < 0.85 else rng.randrange(len(b) + 1)
            b = b[:at] + rng.choice(TOKENS) + b[at:]
        elif r < 0.7:
            at = rng.choice(spots)
            n = rng.choice([10, 99, 101, 500, 5000])
            op = rng.choice(["(", "sin(", "-", "tan(", "tanh("])
            b = b[:at] + op * n + "1" + (")" * n if op.endswith("(") else "") + "+" + b[at:]
        elif r < 0.8:
            i = rng.randrange(len(b)); b = b[:i] + b[i + rng.randint(1, 20):]
        elif r < 0.9:
            i = rng.randrange(len(b)); j = min(len(b), i + rng.randint(1, 120)); b = b[:j] + b[i:j] + b[j:]
        else:
            lines = b.split("\n"); i = rng.randrange(len(lines)); lines.insert(rng.randrange(len(lines) + 1), lines[i]); b = "\n".join(lines)
    return b

def generate(out, count, seed):
    os.makedirs(out, exist_ok=True)
    rng = random.Random(seed)
    models = sorted(f for f in os.listdir(os.path.join(ROOT, "models")) if f.endswith(".toml"))
    texts = {f: open(os.path.join(ROOT, "models", f), encoding="utf-8").read() for f in models}
    files = []
    for name, t in classes().items():
        p = os.path.join(out, f"{name}.toml"); open(p, "w", encoding="utf-8").write(t); files.append(p)
    p = os.path.join(out, "latin1.toml"); open(p, "wb").write(base().replace("angle", "angle \xb0").encode("latin-1")); files.append(p)
    for i in range(count):
        f = rng.choice(models)
        p = os.path.join(out, f"m{i:04d}_{f}")
        open(p, "w", encoding="utf-8").write(mutate(texts[f], rng)); files.append(p)
    return files

def run(binary, files):
    stats = {"accepted": 0, "rejected": 0}
    bad, slow = [], []
    for p in files:
        t0 = time.time()
        r = subprocess.run(["bash", "-c", 'ulimit -v 4194304; exec timeout -s KILL 30 "$0" check "$1"', binary, p],
                           capture_output=True, text=True, errors="replace")
        dt = time.time() - t0
        slow.append((dt, os.path.basename(p)))
        if r.returncode == 0:
            stats["accepted"] += 1
        elif r.returncode == 1 and "-->" in r.stderr:
            stats["rejected"] += 1
        else:
            kind = {101: "panic", 137: "killed (timeout 30 s)", 134: "abort"}.get(r.returncode, f"exit {r.returncode}")
            bad.append((os.path.basename(p), kind, r.stderr.strip().splitlines()[-3:] if r.stderr else []))
    slow.sort(reverse=True)
    print(f"specs: {len(files)}  accepted: {stats['accepted']}  rejected with a location: {stats['rejected']}  failures: {len(bad)}")
    print("slowest: " + ", ".join(f"{n} {d:.2f} s" for d, n in slow[:5]))
    for n, k, tail in bad:
        print(f"FAIL {n}: {k}: {' | '.join(tail)}")
    return 1 if bad else 0

if __name__ == "__main__":
    args = sys.argv[1:]
    count = int(args[args.index("--count") + 1]) if "--count" in args else 400
    seed = int(args[args.index("--seed") + 1]) if "--seed" in args else 11
    files = generate(args[1], count, seed)
    if "--only-generate" in args:
        print(len(files), "specs written"); sys.exit(0)
    sys.exit(run(args[0], files))
