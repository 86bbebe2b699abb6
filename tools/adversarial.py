#!/usr/bin/env python3
"""Adversarial spec campaign for `feedlin-codegen check` (issue 11).

Writes several hundred specs into OUT (mutations of models/*.toml plus hand-written classes: overflowing constants, deep nesting,
expansion blow-ups, hostile text, keyword names), then runs the given binary's `check` on each, one at a time, under a 4 GiB address-space
limit and a 30 s timeout, and prints a table: accepted, rejected with exit 1 and a location, and every failure (panic exit 101, signal,
timeout, exit 1 without a `-->` location). Usage: adversarial.py BINARY OUT [--count N] [--seed S] [--only-generate]

`adversarial.py --cli FEEDLIN OUT` instead runs the `feedlin` binary's hostile command lines and files (issue 31): numeric flags out of
range (exit 2 naming the flag, in 20 s, nothing created, no 20-digit numbers), doctored `runs.csv` rows for `montecarlo-merge` (exit 1
naming PATH:LINE, nothing written), output folders in the way or reused (nothing left behind, no stale run files), and `--replay`
files with bad fields (exit 2 naming the file and key, nothing created). It prints one line per failure and exits 1 if there is any.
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

def cli(binary, out):
    """The CLI sections; returns the failures as (section, case, why)."""
    import json, shutil
    bad = []
    def run(args, timeout=20):
        try:
            return subprocess.run([binary, *args], capture_output=True, text=True, errors="replace", timeout=timeout)
        except subprocess.TimeoutExpired:
            return None
    def fresh(p):
        shutil.rmtree(p, ignore_errors=True)
        return p
    # Numeric flags: (args, flag the message must name).
    d = fresh(os.path.join(out, "flags"))
    sim = ["simulate", "cart_pole", "--case", "1"]
    mc = ["montecarlo", "cart_pole", "--case", "1"]
    flags = [(sim + ["--sample-rate", v], "--sample-rate") for v in ["1e300", "1e-300"]]
    flags += [(sim + ["--wc", v], "--wc") for v in ["1e300", "1e7", "0", "inf", "1" + "0" * 300]]
    # `--flag=-1`: as two arguments clap takes -1 for a flag of its own.
    flags += [(sim + [f"{f}={v}"], f) for f in ["--t-end", "--dt", "--c", "--filter-tau", "--sample-rate"] for v in ["nan", "inf", "-1", "0", "1e300"]]
    flags += [(sim + ["--initial", v], "--initial") for v in ["theta=1e308", "theta=-1e5", "theta=nan"]]
    flags += [(sim + ["--target", "angle=1e9"], "--target"), (sim + ["--param", "m=1e300"], "--param"), (sim + ["--param", "m=inf"], "--param")]
    flags += [(sim + ["--model-error", v], "--model-error") for v in ["1e300", "-100", "nan"]]
    flags += [(sim + ["--limits", f, v], f) for f in ["--filter-wn", "--filter-zeta"] for v in ["1e300", "0", "nan"]]
    flags += [(mc + [f, v], f) for f, v in [("--runs", "100000000"), ("--runs", "0"), ("--threads", "0"), ("--threads", "1e9"),
                                           ("--disperse-params", "50"), ("--disperse-params", "1e300"), ("--tol", "nan"), ("--lanes", "3")]]
    for args, flag in flags:
        r = run(args + ["--out-dir", d])
        case = " ".join(args[4:])[:60]
        if r is None:
            bad.append(("flags", case, "still running after 20 s"))
        elif r.returncode != 2 or flag not in r.stderr:
            bad.append(("flags", case, f"exit {r.returncode}, {r.stderr.strip()[:160]!r}"))
        elif re.search(r"\d{20}", r.stderr):
            bad.append(("flags", case, "a 20-digit number in the message"))
        if os.path.exists(d):
            bad.append(("flags", case, "created the out-dir")); shutil.rmtree(d)
    # Merge files: two shards, then one doctored cell or row at a time.
    root = fresh(os.path.join(out, "merge"))
    shards = [os.path.join(root, f"s{i}") for i in range(2)]
    for i, sd in enumerate(shards):
        r = run(mc + ["--runs", "8", "--seed", "3", "--t-end", "0.5", "--disperse-params", "10", "--shard", f"{i}/2", "--out-dir", sd], 120)
        if r is None or r.returncode != 0:
            bad.append(("merge", "shard run", r.stderr[-300:] if r else "timeout")); return bad
    csv = os.path.join(shards[0], "runs.csv")
    orig = open(csv).read()
    lines = orig.splitlines()
    def cell(col, v):
        c = lines[1].split(","); c[col] = v
        return "\n".join([lines[0], ",".join(c)] + lines[2:]) + "\n"
    doctored = {"nan final_error": cell(8, "NaN"), "inf final_error": cell(8, "inf"), "negative error": cell(8, "-1"),
                "text drawn value": cell(11, "x"), "empty run": cell(0, ""), "unknown reason": cell(2, "fine"),
                "success with reason diverged": "\n".join([lines[0], ",".join(lines[1].split(",")[:1] + ["true", "diverged"] + lines[1].split(",")[3:])] + lines[2:]) + "\n",
                "duplicate row": "\n".join(lines[:2] + lines[1:]) + "\n", "out of range run": cell(0, "9"), "other shard's run": cell(0, "1"),
                "missing cell": "\n".join([lines[0], lines[1].rsplit(",", 1)[0]] + lines[2:]) + "\n", "header": orig.replace("final_error", "final")}
    mout = os.path.join(root, "out")
    for case, text in doctored.items():
        open(csv, "w").write(text)
        r = run(["montecarlo-merge", *shards, "--out-dir", mout])
        if r is None or r.returncode != 1 or not re.search(re.escape(csv) + r":\d+:", r.stderr):
            bad.append(("merge", case, f"exit {r.returncode if r else 'timeout'}, {r.stderr.strip()[:160]!r}" if r else "timeout"))
        if os.path.exists(mout):
            bad.append(("merge", case, "wrote the out-dir")); shutil.rmtree(mout)
    open(csv, "w").write(orig)
    # Out-dirs: a folder in the way of summary.json; a reused folder.
    od = fresh(os.path.join(out, "outdir"))
    os.makedirs(os.path.join(od, "summary.json"))
    for args in [mc + ["--runs", "4", "--t-end", "0.5"], sim + ["--t-end", "0.5"], ["sweep", "trirotor", "--t-end", "0.1"]]:
        r = run(args + ["--out-dir", od], 120)
        left = sorted(os.listdir(od))
        if r is None or r.returncode != 1 or "summary.json" not in r.stderr or left != ["summary.json"]:
            bad.append(("outdir", " ".join(args[:2]) + " with a folder in the way", f"exit {r.returncode if r else 'timeout'}, left {left}"))
    od = fresh(os.path.join(out, "reuse"))
    for runs, worst in [("12", "6"), ("3", "2")]:
        run(mc + ["--runs", runs, "--worst", worst, "--t-end", "0.5", "--disperse-params", "10", "--out-dir", od], 120)
    left = [f for f in os.listdir(od) if f.startswith("run-")]
    if len(left) != 2:
        bad.append(("outdir", "reused campaign folder", f"{len(left)} run files, the second campaign wrote 2"))
    # Replay files.
    rp = fresh(os.path.join(out, "replay"))
    run(mc + ["--runs", "2", "--worst", "1", "--t-end", "0.5", "--out-dir", rp])
    good = json.load(open(os.path.join(rp, [f for f in os.listdir(rp) if f.startswith("run-")][0])))
    for key, value in [("initial", {"theta": "abc"}), ("initial", None), ("initial", [1, 2]), ("initial", {"nosuch": 1}),
                       ("initial", {"theta": 1e300}), ("plant_parameters", {"m": 1}), ("plant_parameters", 3), ("model", "other")]:
        v = dict(good); v[key] = value
        f = os.path.join(rp, "bad.json"); json.dump(v, open(f, "w"))
        ro = os.path.join(rp, "out")
        r = run(sim + ["--replay", f, "--out-dir", ro])
        if r is None or r.returncode != 2 or f not in r.stderr:
            bad.append(("replay", f"{key} = {value!r}", f"exit {r.returncode if r else 'timeout'}, {r.stderr.strip()[:160]!r}" if r else "timeout"))
        if os.path.exists(ro):
            bad.append(("replay", f"{key} = {value!r}", "created the out-dir")); shutil.rmtree(ro)
    return bad

if __name__ == "__main__":
    args = sys.argv[1:]
    if args and args[0] == "--cli":
        failures = cli(args[1], args[2])
        for section, case, why in failures:
            print(f"FAIL {section}: {case}: {why}")
        print(f"cli: {len(failures)} failures")
        sys.exit(1 if failures else 0)
    count = int(args[args.index("--count") + 1]) if "--count" in args else 400
    seed = int(args[args.index("--seed") + 1]) if "--seed" in args else 11
    files = generate(args[1], count, seed)
    if "--only-generate" in args:
        print(len(files), "specs written"); sys.exit(0)
    sys.exit(run(args[0], files))
