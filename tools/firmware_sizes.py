#!/usr/bin/env python3
"""Flash bytes of the f32 C output on a Cortex-M4F, beside CasADi's generated C for the same b, beta (README "Firmware figures").

Usage:
    python3 tools/firmware_sizes.py [SPEC.toml]      (default models/trirotor.toml; a spec with actuators)

Needs arm-none-eabi-gcc with newlib (Debian: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi); the CasADi columns need
`pip install casadi` (tools/casadi_trirotor.py derives the kernels) and are left empty, and said so, without it. The generator is
$FEEDLIN_CODEGEN, or `cargo run --release -p feedlin-codegen` (CARGO_TARGET_DIR is honoured).

Both sides are compiled alike: `-Os -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -ffunction-sections`, CasADi's with
-Dcasadi_real=float. Per function it prints
  - own: the bytes of the function's .text section (its literal pool included);
  - with callees: own plus every function of the same object it calls, transitively, each once (the law's b_beta and solve);
  - linked: what the function adds to a linked image (a main that calls it, newlib-nano, --gc-sections) over a main that calls
    nothing: the function, its callees and whatever it pulls in from libm and libgcc (sinf, or double sin with soft-float helpers).
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CC = os.environ.get("ARM_CC", "arm-none-eabi-gcc")
# EXTRA_CFLAGS (for example -std=c99, which turns off gcc's default contraction of a*b+c into fused multiply-adds) go to both sides.
CPU = ["-Os", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"] + os.environ.get("EXTRA_CFLAGS", "").split()
CFLAGS = CPU + ["-ffunction-sections", "-fdata-sections"]
LINK = ["-Wl,--gc-sections", "--specs=nano.specs", "--specs=nosys.specs"]
# CasADi's generated C in single precision, as its documentation suggests for embedded targets.
CASADI_DEFINES = ["-Dcasadi_real=float"]
BUFFERS = "float x[64], xa[64], v[64], o1[64], o2[64], m, p_arr[64];\n"


def tool(name):
    """A binutils program of the same toolchain as CC (arm-none-eabi-gcc -> arm-none-eabi-readelf)."""
    return re.sub(r"gcc$", name, CC)


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        sys.exit(f"{' '.join(map(str, cmd))} failed:\n{r.stderr}")
    return r.stdout


def generator():
    exe = os.environ.get("FEEDLIN_CODEGEN")
    if exe:
        return [exe]
    return ["cargo", "run", "--quiet", "--release", "-p", "feedlin-codegen", "--"]


def sections(obj):
    """{function: bytes} from the object's .text.NAME sections (one per function with -ffunction-sections)."""
    out = {}
    for line in run([tool("readelf"), "-S", "-W", obj]).splitlines():
        m = re.search(r"\]\s+\.text\.(\S+)\s+PROGBITS\s+\S+\s+\S+\s+([0-9a-f]+)", line)
        if m:
            # gcc's clones (NAME.constprop.0) are functions of their own in the call graph.
            out[m.group(1)] = int(m.group(2), 16)
    return out


def calls(obj):
    """{function: [callee symbols]} from the call relocations of each .rel.text.NAME section."""
    graph, cur = {}, None
    for line in run([tool("readelf"), "-r", "-W", obj]).splitlines():
        m = re.match(r"Relocation section '\.rel\.text\.(\S+)'", line)
        if m:
            cur = m.group(1)
            graph.setdefault(cur, [])
            continue
        m = re.search(r"R_ARM_THM_(?:CALL|JUMP24)\s+\S+\s+(\S+)", line)
        if m and cur:
            graph[cur].append(m.group(1))
    return graph


def closure(fn, sizes, graph):
    """Own bytes plus those of every function of the object it reaches, each once; and the external callees."""
    seen, todo, external = set(), [fn], set()
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        for c in graph.get(f, []):
            if c in sizes:
                todo.append(c)
            else:
                external.add(c)
    return sum(sizes[f] for f in seen), sorted(external)


def flash(elf):
    text, data = run([tool("size"), elf]).splitlines()[1].split()[:2]
    return int(text) + int(data)


def linked(work, tag, sources, main_body, header, defines=()):
    """Bytes the call in main_body adds to a linked image over an empty main (same buffers, same sources, same flags)."""
    sizes = []
    for k, body in enumerate(["return 0;", main_body]):
        c = work / f"main_{tag}_{k}.c"
        c.write_text(f"{header}{BUFFERS}int main(void) {{ {body} }}\n")
        elf = work / f"main_{tag}_{k}.elf"
        run([CC, *CFLAGS, *defines, f"-I{work}", str(c), *map(str, sources), *LINK, "-lm", "-o", str(elf)])
        sizes.append(flash(elf))
    return sizes[1] - sizes[0]


def main():
    spec = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "models/trirotor.toml"
    if shutil.which(CC) is None:
        sys.exit(f"{CC} not found (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    name = spec.stem
    work = Path(tempfile.mkdtemp(prefix="feedlin-firmware-"))
    try:
        run(generator() + ["emit", str(spec), "--lang", "c", "--float", "f32", "--out-dir", str(work)], cwd=ROOT)
        obj = work / f"{name}.o"
        run([CC, *CFLAGS, "-Wall", "-Wextra", "-Werror", "-c", str(work / f"{name}.c"), "-o", str(obj)])
        fsizes, fgraph = sections(obj), calls(obj)
        header = f'#include "{name}.h"\nstatic {name}_params p;\n'
        rows = [
            ("plant b, beta", f"{name}_b_beta", f"return {name}_b_beta(x, &p, o1, o2);", "plant_bb"),
            ("full b_f, beta_f", f"{name}_full_b_beta", f"return {name}_full_b_beta(x, xa, &p, o1, o2);", "full_bb"),
            ("plant law u (b, beta, guarded solve)", f"{name}_law", f"return {name}_law(x, &p, v, o1, &m);", None),
            ("full-system law", f"{name}_full_law", f"return {name}_full_law(x, xa, &p, v, o1, &m);", None),
        ]
        casadi = None
        if subprocess.run(["python3", "-c", "import casadi"], capture_output=True).returncode == 0:
            run(["python3", str(ROOT / "tools/casadi_trirotor.py"), str(spec), str(work / "casadi")])
            cobj = work / "casadi.o"
            run([CC, *CFLAGS, *CASADI_DEFINES, "-c", str(work / "casadi/casadi_kernels.c"), "-o", str(cobj)])
            version = run(["python3", "-c", "import casadi; print(casadi.__version__)"]).strip()
            casadi = (sections(cobj), calls(cobj), version)
        else:
            print("python3 cannot import casadi (pip install casadi): its columns are empty")
        print(f"{name}: f32 C output, {CC} {run([CC, '-dumpversion']).strip()}, {' '.join(CPU)}")
        print()
        print("| function | feedlin own | with callees | linked | CasADi own | with callees | linked | feedlin calls |")
        print("|---|---|---|---|---|---|---|---|")
        for label, fn, body, cfn in rows:
            if fn not in fsizes:
                continue
            own = fsizes[fn]
            total, ext = closure(fn, fsizes, fgraph)
            image = linked(work, fn, [work / f"{name}.c"], body, header)
            cells = ["", "", ""]
            if casadi and cfn in casadi[0]:
                csz, cgr, _ = casadi
                ctotal, cext = closure(cfn, csz, cgr)
                proto = f"int {cfn}(const float** arg, float** res, long long* iw, float* w, int mem);\n"
                cargs = "x, xa, p_arr" if cfn == "full_bb" else "x, p_arr"
                nin = cargs.count(",") + 1
                cbody = f"const float* arg[{nin}] = {{{cargs}}}; float* res[2] = {{o1, o2}}; return {cfn}(arg, res, 0, 0, 0);"
                cimage = linked(work, cfn, [work / "casadi/casadi_kernels.c"], cbody, proto, CASADI_DEFINES)
                cells = [str(csz[cfn]), str(ctotal), f"{cimage} ({', '.join(cext)})"]
            print(f"| {label} | {own} | {total} | {image} | {' | '.join(cells)} | {', '.join(ext)} |")
        text = sum(fsizes.values())
        print(f"\nfeedlin: every function of {name}.c, .text {text} bytes", end="")
        if casadi:
            print(f"; CasADi {casadi[2]}: plant_bb, full_bb and two_aux with their helpers, .text {sum(casadi[0].values())} bytes")
        else:
            print()
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
