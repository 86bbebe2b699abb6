//! C99 back end of the emitter: `NAME.h` and `NAME.c` from the same lowered functions as the Rust output (so they cost the same), with only
//! `<math.h>` and `<stdint.h>`, no allocation and no state: a parameter struct with the spec's defaults, every table function as
//! `int NAME_fn(inputs..., const NAME_params *p, outputs...)` returning 0 or a documented error code, row-major outputs, and `NAME_call`,
//! the same function table by index as the Rust `Model::call`.

mod extra;
pub mod lanes;
mod lu;

pub(crate) use extra::add_report;

use crate::backend::rust::Float;
use crate::expr::{Func, SymId};
use crate::front::model::{Kind, Model, Symbol};
use crate::lower::dag::{Dag, Id, Node};
use crate::lower::frame::system_args;
use crate::lower::plan::{describe, Arg, Item, Plan, System};
use crate::lower::{Lowered, LoweredPlan};
use std::fmt::Write as _;

/// The header and the source of one model.
pub struct CFiles {
    pub header: String,
    pub source: String,
}

/// C99 keywords and the names `<math.h>` declares that a spec name could collide with.
const RESERVED: &[&str] = &[
    "auto",
    "break",
    "case",
    "char",
    "const",
    "continue",
    "default",
    "do",
    "double",
    "else",
    "enum",
    "extern",
    "float",
    "for",
    "goto",
    "if",
    "inline",
    "int",
    "long",
    "register",
    "restrict",
    "return",
    "short",
    "signed",
    "sizeof",
    "static",
    "struct",
    "switch",
    "typedef",
    "union",
    "unsigned",
    "void",
    "volatile",
    "while",
    "_Bool",
    "_Complex",
    "_Imaginary",
    "sin",
    "cos",
    "tan",
    "exp",
    "log",
    "sqrt",
    "atan",
    "sinh",
    "cosh",
    "tanh",
    "pow",
    "fabs",
    "p",
    "x",
    "xa",
    "u",
    "v",
    "xdot",
    "out",
];

/// A spec name as a C identifier (spec names are ASCII identifiers; reserved ones get a trailing underscore).
pub(crate) fn c_name(name: &str) -> String {
    if RESERVED.contains(&name) {
        format!("{name}_")
    } else {
        name.to_string()
    }
}

pub(crate) struct Cx<'a> {
    pub(crate) m: &'a Model,
    syms: &'a [Symbol],
    xdot_syms: &'a [SymId],
    frames: &'a crate::lower::frame::Frames,
    solves: &'a crate::lower::solve::Solves,
    /// `NAME_` prefix of every global symbol.
    pub(crate) pre: String,
    pub(crate) ft: &'static str,
    pub(crate) f32: bool,
}

impl Cx<'_> {
    fn fun(&self, f: Func) -> String {
        let base = match f {
            Func::Log => "log",
            other => other.name(),
        };
        format!("{base}{}", if self.f32 { "f" } else { "" })
    }

    pub(crate) fn num(&self, v: f64) -> String {
        let s = if v.is_finite() && v == v.trunc() && v.abs() < 1e15 {
            format!("{v:.1}")
        } else {
            format!("{v:e}")
        };
        let s = if self.f32 { format!("{s}f") } else { s };
        if v < 0.0 {
            format!("({s})")
        } else {
            s
        }
    }

    /// The C expression reading symbol k from the function's arguments.
    pub(crate) fn var(&self, k: SymId) -> String {
        let s = &self.syms[k];
        let pos = |list: &[SymId]| list.iter().position(|&j| j == k).unwrap_or(0);
        match s.kind {
            Kind::Param => format!("p->{}", c_name(&s.name)),
            Kind::State => format!("x[{}]", pos(&self.m.states)),
            Kind::Input => format!("u[{}]", pos(&self.m.inputs)),
            Kind::ActState => format!("xa[{}]", pos(&self.m.act_states)),
            Kind::StateRate => format!("xdot[{}]", pos(self.xdot_syms)),
            _ => format!("ua[{}]", pos(&self.m.act_inputs)),
        }
    }

    /// Statements computing the roots (shared nodes in temporaries `t<k>`, input angles' sin and cos from the lane kernel), and each root's expression.
    fn lower(&self, dag: &Dag, roots: &[Id]) -> (String, Vec<String>) {
        let (stmts, outs, _) = crate::backend::c::lanes::lower_stmts(self, dag, roots);
        (stmts.concat(), outs)
    }

    /// A node as a fully parenthesised C expression (shared nodes by name).
    pub(crate) fn expr(&self, dag: &Dag, id: Id, names: &[Option<String>]) -> String {
        if let Some(n) = &names[id] {
            return n.clone();
        }
        let sub = |c: Id| self.expr(dag, c, names);
        match &dag.nodes[id] {
            Node::Add(v) => format!(
                "({})",
                v.iter().map(|&c| sub(c)).collect::<Vec<_>>().join(" + ")
            ),
            Node::Mul(v) => format!(
                "({})",
                v.iter().map(|&c| sub(c)).collect::<Vec<_>>().join(" * ")
            ),
            Node::Neg(a) => format!("(-{})", sub(*a)),
            Node::Div(a, b) => format!("({} / {})", sub(*a), sub(*b)),
            Node::Powf(a, b) => format!(
                "pow{}({}, {})",
                if self.f32 { "f" } else { "" },
                sub(*a),
                sub(*b)
            ),
            Node::Call(f, a) => format!("{}({})", self.fun(*f), sub(*a)),
            Node::Var(_) | Node::Const(_) => unreachable!("leaves are always named"),
        }
    }

    /// `const double *x, const NAME_params *p` and friends for a list of arguments.
    pub(crate) fn params(&self, args: &[Arg]) -> Vec<String> {
        args.iter()
            .map(|a| match a {
                Arg::P => format!("const {}params *p", self.pre),
                other => format!("const {} *{}", self.ft, other.name()),
            })
            .collect()
    }
}

/// A `/* ... */` block of documentation lines (no `*/` can appear: spec text is printed with it broken).
pub(crate) fn comment(text: &str) -> String {
    let mut s = String::from("/*\n");
    for l in text.replace("*/", "* /").lines() {
        let _ = writeln!(s, " * {l}");
    }
    s.push_str(" */\n");
    s
}

/// One C function: its doc comment, prototype and body.
struct CFn {
    doc: String,
    proto: String,
    body: String,
    /// Index in the Rust function table and the output length, for `NAME_call`; None for helpers outside the table.
    table: Option<(usize, usize, Vec<Arg>)>,
    name: String,
}

/// Emits the C header and source of one model from its lowered plan.
pub fn emit(
    m: &Model,
    plan: &Plan,
    lowered: &LoweredPlan,
    zero_dynamics: &crate::analysis::zero_dynamics::Analysis,
    spec_path: &str,
    float: Float,
) -> CFiles {
    let f32 = float == Float::F32;
    let cx = Cx {
        m,
        syms: &lowered.syms,
        xdot_syms: &lowered.xdot_syms,
        frames: &lowered.frames,
        solves: &lowered.solves,
        pre: format!("{}_", m.name),
        ft: if f32 { "float" } else { "double" },
        f32,
    };
    let mut fns: Vec<CFn> = vec![];
    let mut index = 0usize;
    for (item, l) in &lowered.items {
        let mut f = match (item, l) {
            (Item::Matrix(f), Some(l)) => matrix_fn(&cx, f, l),
            (Item::BBeta(s), Some(l)) => b_beta_fn(&cx, *s, l),
            (Item::Det(s), Some(l)) => det_fn(&cx, *s, l),
            (Item::FactorMargin(s), Some(l)) => factor_margin_fn(&cx, *s, l),
            (Item::Law(_) | Item::Alpha(_) | Item::Margin(_), _) => law_fn(&cx, item),
            (other, Some(l)) => match crate::backend::c::extra::fused(&cx, other, l) {
                Some((doc, proto, body, name)) => CFn {
                    doc,
                    proto,
                    body,
                    table: None,
                    name,
                },
                None => continue,
            },
            _ => continue,
        };
        if let Some(frame) = item.id().and_then(|id| lowered.frames.function(id)) {
            f.table = Some((index, frame.out_len(), frame.arg_list()));
            index += 1;
        }
        fns.push(f);
    }
    let sizes: std::collections::BTreeSet<usize> = plan
        .systems
        .iter()
        .map(|&s| lowered.frames.system(s).outputs)
        .collect();
    // Issue 32: the unrolled solves, the generic one only where a law still calls it, and the zero dynamics (lu.rs and extra.rs beside this file).
    let generic: std::collections::BTreeSet<usize> = sizes
        .iter()
        .copied()
        .filter(|&n| crate::backend::c::lu::needs_generic(&lowered.solves, n))
        .collect();
    let cs = crate::backend::c::lu::CSolve {
        pre: &cx.pre,
        ft: cx.ft,
        f32,
    };
    let (th, ts) = crate::backend::c::lu::two_stage_solves(&cs, &lowered.solves);
    let mut unrolled = crate::backend::c::lu::solves(&cs, &lowered.solves);
    unrolled.push_str(&ts);
    let (zh, zs) = crate::backend::c::extra::zero_dynamics(&cx, lowered, &zero_dynamics.plant);
    let mut header = header(&cx, &fns, spec_path);
    crate::backend::c::extra::before_endif(&mut header, &format!("{th}{zh}"));
    let mut source = source(&cx, &fns, (&sizes, &generic, &unrolled), spec_path);
    source.push_str(&zs);
    CFiles { header, source }
}

fn matrix_fn(cx: &Cx, f: &crate::lower::plan::FnDef, l: &Lowered) -> CFn {
    let name = f.id.name().to_string();
    let targets: Vec<String> = (0..l.roots.len()).map(|k| format!("out[{k}]")).collect();
    let b = crate::backend::c::lanes::lower_into(cx, &l.dag, &l.roots, &targets);
    let mut params = cx.params(&f.args);
    params.push(format!("{} *out", cx.ft));
    CFn {
        doc: format!(
            "{}\nOutput: {} x {}, row-major ({} entries). Returns 0.",
            f.doc,
            f.rows,
            f.cols,
            f.rows * f.cols
        ),
        proto: format!("int {}{name}({})", cx.pre, params.join(", ")),
        body: format!("{b}    return 0;\n"),
        table: None,
        name,
    }
}

fn b_beta_fn(cx: &Cx, s: System, l: &Lowered) -> CFn {
    let m = cx.frames.system(s).outputs;
    let targets: Vec<String> = (0..l.roots.len())
        .map(|k| {
            if k < m {
                format!("b[{k}]")
            } else {
                format!("beta[{}]", k - m)
            }
        })
        .collect();
    let b = crate::backend::c::lanes::lower_into(cx, &l.dag, &l.roots, &targets);
    let mut params = cx.params(&system_args(s));
    params.push(format!("{} *b", cx.ft));
    params.push(format!("{} *beta", cx.ft));
    CFn {
        doc: format!("b ({m}) and beta ({m} x {m}, row-major) of the {} together, with shared subexpressions. Returns 0.", describe(s)),
        proto: format!("int {}{}b_beta({})", cx.pre, s.prefix(), params.join(", ")),
        body: format!("{b}    return 0;\n"),
        table: None,
        name: format!("{}b_beta", s.prefix()),
    }
}

fn det_fn(cx: &Cx, s: System, l: &Lowered) -> CFn {
    let sys = cx.frames.system(s);
    let (body, outs) = cx.lower(&l.dag, &l.roots);
    let mut params = cx.params(&system_args(s));
    params.push(format!("{} *out", cx.ft));
    let name = format!("{}det_beta", s.prefix());
    CFn {
        doc: format!(
            "det beta of the {}, from its factored form: {}.\nSingular set: {}.\nWrites out[0]; returns 0.",
            describe(s),
            sys.det,
            sys.singular_set
        ),
        proto: format!("int {}{name}({})", cx.pre, params.join(", ")),
        body: format!("{body}    out[0] = {};\n    return 0;\n", outs[0]),
        table: None,
        name,
    }
}

fn factor_margin_fn(cx: &Cx, s: System, l: &Lowered) -> CFn {
    let factors = &cx.frames.system(s).guard_factors;
    let (body, outs) = cx.lower(&l.dag, &l.roots);
    let abs = if cx.f32 { "fabsf" } else { "fabs" };
    let mut b = format!("{body}    {} m = {};\n", cx.ft, cx.num(1.0));
    for ((_, scale), o) in factors.iter().zip(&outs) {
        let _ = writeln!(
            b,
            "    {{\n        const {} a = {abs}({o}) * {};\n        if (a < m || a != a) m = a; /* a NaN factor counts as singular */\n    }}",
            cx.ft,
            cx.num(1.0 / scale)
        );
    }
    b.push_str(&format!("    return m == m ? m : {};\n", cx.num(0.0)));
    let name = format!("{}singular_factor_margin", s.prefix());
    CFn {
        doc: format!(
            "Singularity guard of the {}'s laws, in [0, 1]: the smallest |f_k| / s_k over det beta's state-dependent factors with positive exponent, each relative to its typical size (see the Rust docs), 0 where a factor is not finite.",
            describe(s)
        ),
        proto: format!("static {} {}{name}({})", cx.ft, cx.pre, cx.params(&system_args(s)).join(", ")),
        body: b,
        table: None,
        name,
    }
}

fn law_fn(cx: &Cx, item: &Item) -> CFn {
    let s = match item {
        Item::Law(s) | Item::Alpha(s) | Item::Margin(s) => *s,
        _ => unreachable!("law_fn takes laws"),
    };
    let sys = cx.frames.system(s);
    let n = sys.outputs;
    let pre = &cx.pre;
    let sp = s.prefix();
    let args = system_args(s);
    let call: Vec<&str> = args.iter().map(|a| a.name()).collect();
    let call = call.join(", ");
    let guarded = sys.guarded;
    let solve = crate::backend::c::lu::system_solve(pre, cx.solves, s);
    let ft = cx.ft;
    let mut b = format!("    {ft} b[{n}], beta[{}], rhs[{n}], fm = {}, pivot;\n    int rc;\n    {pre}{sp}b_beta({call}, b, beta);\n", n * n, cx.num(1.0));
    if guarded {
        let _ = writeln!(b, "    fm = {pre}{sp}singular_factor_margin({call});");
    }
    let sing = &sys.singular_set;
    let undef = &sys.undefined_where;
    let undef = if undef.is_empty() {
        String::new()
    } else {
        format!("\nUndefined where {undef} (beta is not finite there).")
    };
    match item {
        Item::Margin(_) => {
            b.push_str(&format!("    (void)rhs;\n    (void)rc;\n    pivot = {pre}margin_{n}(beta);\n    out[0] = fm < pivot ? fm : pivot;\n    return 0;\n"));
            let mut params = cx.params(&args);
            params.push(format!("{ft} *out"));
            CFn {
                doc: format!("Scale-free singularity margin of the {}'s beta in [0, 1]: the smaller of the row-equilibrated LU pivot ratio and the factor margin. The laws refuse below {pre}SINGULARITY_TOLERANCE.\nSingular set: {sing}.{undef}\nWrites out[0]; returns 0.", describe(s)),
                proto: format!("int {pre}{sp}singularity_margin({})", params.join(", ")),
                body: b,
                table: None,
                name: format!("{sp}singularity_margin"),
            }
        }
        _ => {
            let law = matches!(item, Item::Law(_));
            for i in 0..n {
                let _ = writeln!(
                    b,
                    "    rhs[{i}] = {}b[{i}];",
                    if law {
                        format!("v[{i}] - ")
                    } else {
                        "-".into()
                    }
                );
            }
            b.push_str(&format!(
                "    if (fm < {pre}SINGULARITY_TOLERANCE) {{\n        if (margin) *margin = fm;\n        return {pre}ERR_SINGULAR;\n    }}\n    rc = {solve}(beta, rhs, u, &pivot);\n    if (margin) *margin = fm < pivot ? fm : pivot;\n    return rc;\n"
            ));
            let mut params = cx.params(&args);
            let mut table_args = args.clone();
            if law {
                params.push(format!("const {ft} *v"));
                table_args.push(Arg::V);
            }
            params.push(format!("{ft} *u"));
            params.push(format!("{ft} *margin"));
            let (fname, what) = if law {
                (
                    format!("{sp}law"),
                    "Feedback-linearising law: u with beta u = v - b, so that y^(r) = v.",
                )
            } else {
                (
                    format!("{sp}alpha"),
                    "alpha = -beta^-1 b (the law at v = 0).",
                )
            };
            CFn {
                doc: format!("{what} System: the {}.\nReturns 0, {pre}ERR_SINGULAR where the singularity margin is below {pre}SINGULARITY_TOLERANCE, or {pre}ERR_NONFINITE; writes the margin to *margin when margin is not NULL (u is left unspecified on error).\nSingular set: {sing}.{undef}", describe(s)),
                proto: format!("int {pre}{fname}({})", params.join(", ")),
                body: b,
                table: None,
                name: fname,
            }
        }
    }
}

fn header(cx: &Cx, fns: &[CFn], spec_path: &str) -> String {
    let (m, pre) = (cx.m, &cx.pre);
    let up = m.name.to_uppercase();
    let mut h = format!("/* @generated by feedlin-codegen from {spec_path} (`feedlin-codegen emit {spec_path} --lang c`). Do not edit; edit the spec. */\n");
    h.push_str(&comment(&format!(
        "Model `{}`: {}\n\nC99, <math.h> and <stdint.h> only, no allocation, no state. Arrays are row-major; states, inputs and parameters in spec order.\nStates: {}.\nInputs: {}.\nOutputs: {}.",
        m.name,
        m.doc,
        names(m, &m.states).join(", "),
        names(m, &m.inputs).join(", "),
        m.outputs.iter().map(|o| format!("{} = {}", o.name, o.text)).collect::<Vec<_>>().join(", ")
    )));
    let _ = writeln!(
        h,
        "#ifndef FEEDLIN_{up}_H\n#define FEEDLIN_{up}_H\n\n#include <stdint.h>\n"
    );
    let na = m.act_states.len();
    let dims = [
        ("NX", m.states.len()),
        ("NU", m.inputs.len()),
        ("NA", na),
        ("NUA", m.act_inputs.len()),
        ("NP", m.params.len()),
    ];
    for (k, v) in dims {
        let _ = writeln!(h, "#define {pre}{k} {v}");
    }
    let tol = if cx.f32 {
        1e-12 / f64::EPSILON * f32::EPSILON as f64
    } else {
        1e-12
    };
    let _ = writeln!(h, "/* Laws refuse where the singularity margin is below this. */\n#define {pre}SINGULARITY_TOLERANCE {}\n/* Return codes. */\n#define {pre}OK 0\n#define {pre}ERR_SINGULAR 1\n#define {pre}ERR_NONFINITE 2\n#define {pre}ERR_NO_FUNCTION 3\n", cx.num(tol));
    let _ = writeln!(h, "/* Parameters, named as in the spec (a C keyword gets a trailing underscore). */\ntypedef struct {{");
    for &k in &m.params {
        let _ = writeln!(
            h,
            "    {} {}; /* default {} */",
            cx.ft,
            c_name(m.sym_name(k)),
            m.syms[k].default
        );
    }
    if m.params.is_empty() {
        let _ = writeln!(h, "    {} unused_; /* the spec has no parameters */", cx.ft);
    }
    let _ = writeln!(h, "}} {pre}params;\n\n/* Fills p with the spec's defaults. */\nvoid {pre}params_default({pre}params *p);\n");
    for f in fns.iter().filter(|f| !f.proto.starts_with("static")) {
        h.push_str(&comment(&f.doc));
        let _ = writeln!(h, "{};\n", f.proto);
    }
    let n_table = fns.iter().filter(|f| f.table.is_some()).count();
    let _ = writeln!(h, "/* The function table, in the order of the Rust `Model::call` (index: name). */\n#define {pre}FN_COUNT {n_table}");
    for f in fns {
        if let Some((i, _, _)) = &f.table {
            let _ = writeln!(h, "#define {pre}FN_{} {i}", f.name.to_uppercase());
        }
    }
    let _ = writeln!(h, "/* Output length of table function fn, 0 for an unknown index. */\nint {pre}fn_len(int fn);");
    let _ = writeln!(h, "/* Table function fn with every argument given (unused ones may be NULL): returns its code, or {pre}ERR_NO_FUNCTION. For laws out receives u. */");
    let _ = writeln!(h, "int {pre}call(int fn, const {ft} *x, const {ft} *xa, const {ft} *u, const {ft} *xdot, const {ft} *v, const {pre}params *p, {ft} *out);\n\n#endif", ft = cx.ft);
    h
}

fn names(m: &Model, list: &[SymId]) -> Vec<String> {
    list.iter()
        .map(|&k| format!("{} {}", m.sym_name(k), m.syms[k].desc))
        .collect()
}

/// The guarded LU solve and pivot-ratio margin for an n x n row-major matrix (the Rust interface's `solve` and `margin`, in C).
fn solve_fns(cx: &Cx, n: usize, generic: bool) -> String {
    let (pre, ft) = (&cx.pre, cx.ft);
    let abs = if cx.f32 { "fabsf" } else { "fabs" };
    let zero = cx.num(0.0);
    let one = cx.num(1.0);
    let text = format!(
        "/* LU with partial pivoting of the row-equilibrated {n} x {n} matrix a (row-major) in place of m; returns the pivot ratio (0 when singular or not finite). */
static {ft} {pre}lu_{n}(const {ft} *a, {ft} m[{n}][{n}], int perm[{n}], {ft} scale[{n}]) {{
    int i, j, k;
    {ft} pmin = {zero}, pmax = {zero};
    for (i = 0; i < {n}; i++) {{
        {ft} amax = {zero};
        for (j = 0; j < {n}; j++) {{
            if (!(a[i * {n} + j] - a[i * {n} + j] == {zero})) return {zero};
            if ({abs}(a[i * {n} + j]) > amax) amax = {abs}(a[i * {n} + j]);
        }}
        scale[i] = amax > {zero} ? {one} / amax : {one};
        for (j = 0; j < {n}; j++) m[i][j] = a[i * {n} + j] * scale[i];
        perm[i] = i;
    }}
    for (k = 0; k < {n}; k++) {{
        int piv = k;
        {ft} d;
        /* The last of equal candidates, as Rust's max_by: row equilibration makes exact ties (entries of 1) common. */
        for (i = k + 1; i < {n}; i++) if ({abs}(m[i][k]) >= {abs}(m[piv][k])) piv = i;
        if (piv != k) {{
            int t = perm[k];
            perm[k] = perm[piv];
            perm[piv] = t;
            for (j = 0; j < {n}; j++) {{ {ft} s = m[k][j]; m[k][j] = m[piv][j]; m[piv][j] = s; }}
        }}
        d = m[k][k];
        if (k == 0 || {abs}(d) < pmin) pmin = {abs}(d);
        if ({abs}(d) > pmax) pmax = {abs}(d);
        if (d == {zero}) continue;
        for (i = k + 1; i < {n}; i++) {{
            {ft} l = m[i][k] / d;
            m[i][k] = l;
            for (j = k + 1; j < {n}; j++) m[i][j] -= l * m[k][j];
        }}
    }}
    /* A NaN ratio (a row whose largest entry is subnormal: its reciprocal overflows) is a singular matrix. */
    {{
        {ft} r = pmax > {zero} ? pmin / pmax : {zero};
        return r == r ? r : {zero};
    }}
}}

static {ft} {pre}margin_{n}(const {ft} *a) {{
    {ft} m[{n}][{n}], scale[{n}];
    int perm[{n}];
    return {pre}lu_{n}(a, m, perm, scale);
}}

/* Solves a u = rhs; {pre}ERR_SINGULAR where the pivot ratio (written to *ratio) is below the tolerance. */
static int {pre}solve_{n}(const {ft} *a, const {ft} *rhs, {ft} *u, {ft} *ratio) {{
    {ft} m[{n}][{n}], scale[{n}], y[{n}];
    int perm[{n}], i, j;
    for (i = 0; i < {n}; i++) if (!(rhs[i] - rhs[i] == {zero})) {{ *ratio = {zero}; return {pre}ERR_NONFINITE; }}
    *ratio = {pre}lu_{n}(a, m, perm, scale);
    if (!(*ratio >= {pre}SINGULARITY_TOLERANCE)) return {pre}ERR_SINGULAR;
    for (i = 0; i < {n}; i++) {{
        {ft} s = rhs[perm[i]] * scale[perm[i]];
        for (j = 0; j < i; j++) s -= m[i][j] * y[j];
        y[i] = s;
    }}
    for (i = {n} - 1; i >= 0; i--) {{
        {ft} s = y[i];
        for (j = i + 1; j < {n}; j++) s -= m[i][j] * u[j];
        u[i] = s / m[i][i];
    }}
    for (i = 0; i < {n}; i++) if (!(u[i] - u[i] == {zero})) return {pre}ERR_NONFINITE;
    return {pre}OK;
}}

"
    );
    // The generic solve only where a law calls it: the unrolled ones (codegen/src/backend/c/lu.rs) replace it up to lu::MAX_UNROLLED and for sparse betas.
    match text.find("/* Solves a u = rhs;") {
        Some(at) if !generic => text[..at].to_string(),
        _ => text,
    }
}

fn source(
    cx: &Cx,
    fns: &[CFn],
    (sizes, generic, unrolled): (
        &std::collections::BTreeSet<usize>,
        &std::collections::BTreeSet<usize>,
        &str,
    ),
    spec_path: &str,
) -> String {
    let (m, pre, ft) = (cx.m, &cx.pre, cx.ft);
    let mut c = format!("/* @generated by feedlin-codegen from {spec_path}. Do not edit; edit the spec. */\n#include <math.h>\n#include <stdint.h>\n#include \"{}.h\"\n\n", m.name);
    let _ = writeln!(c, "void {pre}params_default({pre}params *p) {{");
    for &k in &m.params {
        let _ = writeln!(
            c,
            "    p->{} = {};",
            c_name(m.sym_name(k)),
            cx.num(m.syms[k].default)
        );
    }
    if m.params.is_empty() {
        let _ = writeln!(c, "    p->unused_ = {};", cx.num(0.0));
    }
    c.push_str("}\n\n");
    let bodies: String = fns.iter().map(|f| f.body.as_str()).collect();
    c.push_str(&crate::backend::c::lanes::helper(&bodies));
    for &n in sizes {
        c.push_str(&solve_fns(cx, n, generic.contains(&n)));
    }
    c.push_str(unrolled);
    // Helpers first (they are static), then the rest in plan order.
    for f in fns.iter().filter(|f| f.proto.starts_with("static")) {
        let _ = writeln!(
            c,
            "{} {{\n{}}}\n",
            f.proto,
            silence_unused(&f.proto, &f.body)
        );
    }
    for f in fns.iter().filter(|f| !f.proto.starts_with("static")) {
        let body = silence_unused(&f.proto, &f.body);
        let _ = writeln!(c, "{} {{\n{body}}}\n", f.proto);
    }
    let _ = writeln!(c, "int {pre}fn_len(int fn) {{\n    switch (fn) {{");
    for f in fns {
        if let Some((i, len, _)) = &f.table {
            let _ = writeln!(c, "    case {i}: return {len};");
        }
    }
    c.push_str("    default: return 0;\n    }\n}\n\n");
    let _ = writeln!(c, "int {pre}call(int fn, const {ft} *x, const {ft} *xa, const {ft} *u, const {ft} *xdot, const {ft} *v, const {pre}params *p, {ft} *out) {{");
    c.push_str("    (void)x; (void)xa; (void)u; (void)xdot; (void)v;\n    switch (fn) {\n");
    for f in fns {
        if let Some((i, _, args)) = &f.table {
            let mut a: Vec<&str> = args.iter().map(|a| a.name()).collect();
            a.push("out");
            if f.name.ends_with("law") || f.name.ends_with("alpha") {
                a.push("0");
            }
            let _ = writeln!(c, "    case {i}: return {pre}{}({});", f.name, a.join(", "));
        }
    }
    let _ = writeln!(c, "    default: return {pre}ERR_NO_FUNCTION;\n    }}\n}}");
    c
}

/// `(void)name;` for each pointer argument the body never reads, so `-Wall -Wextra -Werror` accepts functions that ignore an argument.
fn silence_unused(proto: &str, body: &str) -> String {
    let args = proto
        .split_once('(')
        .map(|(_, a)| a.trim_end_matches(')'))
        .unwrap_or("");
    let mut pre = String::new();
    for a in args.split(", ") {
        let name = a.rsplit(['*', ' ']).next().unwrap_or("");
        let used = body.match_indices(name).any(|(i, _)| {
            let before = body[..i]
                .chars()
                .last()
                .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
            let after = body[i + name.len()..]
                .chars()
                .next()
                .is_none_or(|c| !(c.is_alphanumeric() || c == '_'));
            before && after
        });
        if !name.is_empty() && !used {
            let _ = writeln!(pre, "    (void){name};");
        }
    }
    format!("{pre}{body}")
}
