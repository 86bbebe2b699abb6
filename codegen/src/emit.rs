//! Fifth pipeline stage: builds the Rust tokens of one model module (dimension consts, names, `Params`, one function per derived quantity, the laws, and the registry entry) from the derivation.

use crate::derive::{Derivation, Det, Term};
use crate::expr::{Expr, Func};
use crate::model::{Kind, Model, Symbol};
use crate::optimize::{tree_op_count, Dag, Id, Node};
use crate::pretty;
use proc_macro2::{Ident, Literal, Span, TokenStream};
use quote::{format_ident, quote};

/// Which arguments a generated function takes (always in this order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arg {
    X,
    Xa,
    U,
    XDot,
    P,
}

impl Arg {
    /// The argument's name in [`FnInfo`](../feedlin_generated/struct.FnInfo.html) and in typed signatures.
    fn name(self) -> &'static str {
        match self {
            Arg::X => "x",
            Arg::Xa => "xa",
            Arg::U => "u",
            Arg::XDot => "xdot",
            Arg::P => "p",
        }
    }

    /// Tokens converting the slice-based `a: &crate::Args` into this typed argument.
    fn typed_from_args(self) -> TokenStream {
        match self {
            Arg::X => quote!(&nalgebra::SVector::<f64, NX>::from_column_slice(&a.x[..NX])),
            Arg::Xa => quote!(&nalgebra::SVector::<f64, NA>::from_column_slice(
                &a.xa[..NA]
            )),
            Arg::U => quote!(&nalgebra::SVector::<f64, NU>::from_column_slice(&a.u[..NU])),
            Arg::XDot => quote!(&nalgebra::SVector::<f64, NX>::from_column_slice(
                &a.xdot[..NX]
            )),
            Arg::P => quote!(&Params::from_slice(a.p)),
        }
    }
}

/// One generated function: a matrix (row-major) of expressions.
pub struct FnDef {
    pub name: String,
    pub doc: String,
    pub args: Vec<Arg>,
    pub rows: usize,
    pub cols: usize,
    pub exprs: Vec<Expr>,
    pub row_names: Vec<String>,
    pub col_names: Vec<String>,
}

/// One finite-difference relation: target[ti] = sum_l d source[si] / d wrt_l * along_l.
pub struct CheckDef {
    pub target: String,
    pub target_idx: usize,
    pub source: String,
    pub source_idx: usize,
    pub wrt: &'static str,
    /// `("unit", l)`, `("col:FN", c)` or `("xdot", 0)`.
    pub along: (String, usize),
}

/// Operation counts of one function.
pub struct OpCount {
    pub name: String,
    pub before: usize,
    pub after: usize,
}

/// Everything the emitter produces for one model.
pub struct Emitted {
    pub tokens: TokenStream,
    /// Documentation of the module (goes on its `mod` item, since an included file cannot hold inner attributes).
    pub module_doc: String,
    pub ops: Vec<OpCount>,
}

/// Doc text with a leading space on every line, so the rendered `///` comments read naturally.
fn doc_text(s: &str) -> String {
    s.lines()
        .map(|l| {
            if l.is_empty() {
                String::new()
            } else {
                format!(" {l}")
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn lit(v: f64) -> TokenStream {
    let l = Literal::f64_unsuffixed(v.abs());
    if v < 0.0 {
        quote!(-#l)
    } else {
        quote!(#l)
    }
}

/// A Rust identifier for a spec name: raw for keywords, suffixed where raw identifiers are not allowed.
pub fn ident(name: &str) -> Ident {
    const KW: &[&str] = &[
        "as", "break", "const", "continue", "else", "enum", "extern", "false", "fn", "for", "if",
        "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return",
        "static", "struct", "trait", "true", "type", "unsafe", "use", "where", "while", "async",
        "await", "dyn", "abstract", "become", "box", "do", "final", "macro", "override", "priv",
        "typeof", "unsized", "virtual", "yield", "try", "gen",
    ];
    match name {
        "self" | "Self" | "super" | "crate" | "_" => format_ident!("{}_", name),
        n if KW.contains(&n) => Ident::new_raw(n, Span::call_site()),
        n => format_ident!("{}", n),
    }
}

struct Body<'a> {
    syms: &'a [Symbol],
    m: &'a Model,
    xdot_base: usize,
}

impl Body<'_> {
    /// Local variable bound to symbol k.
    fn local(&self, k: usize) -> Ident {
        if k >= self.xdot_base {
            return format_ident!("xd_{}", self.m.sym_name(self.m.states[k - self.xdot_base]));
        }
        let s = &self.syms[k];
        let prefix = match s.kind {
            Kind::Param => "p",
            Kind::State => "x",
            Kind::Input => "u",
            Kind::ActState => "a",
            _ => "w",
        };
        format_ident!("{}_{}", prefix, s.name)
    }

    fn binding(&self, k: usize) -> TokenStream {
        let l = self.local(k);
        if k >= self.xdot_base {
            let i = Literal::usize_unsuffixed(k - self.xdot_base);
            return quote!(let #l = xdot[#i];);
        }
        let s = &self.syms[k];
        let pos = |list: &[usize]| {
            Literal::usize_unsuffixed(list.iter().position(|&j| j == k).unwrap_or(0))
        };
        match s.kind {
            Kind::Param => {
                let f = ident(&s.name);
                quote!(let #l = p.#f;)
            }
            Kind::State => {
                let i = pos(&self.m.states);
                quote!(let #l = x[#i];)
            }
            Kind::Input => {
                let i = pos(&self.m.inputs);
                quote!(let #l = u[#i];)
            }
            Kind::ActState => {
                let i = pos(&self.m.act_states);
                quote!(let #l = xa[#i];)
            }
            _ => {
                let i = pos(&self.m.act_inputs);
                quote!(let #l = ua[#i];)
            }
        }
    }

    /// Statements computing the roots, and the expression of each root; nodes used more than once become `let` temporaries, and sin/cos of one argument use one `sin_cos`.
    fn lower(&self, dag: &Dag, roots: &[Id]) -> (TokenStream, Vec<TokenStream>) {
        let mut uses = vec![0usize; dag.nodes.len()];
        let mut order = vec![];
        let mut seen = vec![false; dag.nodes.len()];
        fn visit(dag: &Dag, id: Id, uses: &mut [usize], seen: &mut [bool], order: &mut Vec<Id>) {
            uses[id] += 1;
            if std::mem::replace(&mut seen[id], true) {
                return;
            }
            for c in dag.children(id) {
                visit(dag, c, uses, seen, order);
            }
            order.push(id);
        }
        for &r in roots {
            visit(dag, r, &mut uses, &mut seen, &mut order);
        }
        let mut vars: Vec<usize> = order
            .iter()
            .filter_map(|&id| {
                if let Node::Var(k) = dag.nodes[id] {
                    Some(k)
                } else {
                    None
                }
            })
            .collect();
        vars.sort_unstable();
        let mut stmts: Vec<TokenStream> = vars.iter().map(|&k| self.binding(k)).collect();
        // Sin and cos nodes of each argument, for sin_cos pairing.
        let mut trig: std::collections::HashMap<Id, (Option<Id>, Option<Id>)> = Default::default();
        for &id in &order {
            if let Node::Call(f @ (Func::Sin | Func::Cos), a) = dag.nodes[id] {
                let e = trig.entry(a).or_default();
                if f == Func::Sin {
                    e.0 = Some(id)
                } else {
                    e.1 = Some(id)
                }
            }
        }
        let mut names: Vec<Option<TokenStream>> = vec![None; dag.nodes.len()];
        let mut count = 0usize;
        for &id in &order {
            let node = &dag.nodes[id];
            match node {
                Node::Var(k) => {
                    let l = self.local(*k);
                    names[id] = Some(quote!(#l));
                    continue;
                }
                Node::Const(b) => {
                    names[id] = Some(lit(f64::from_bits(*b)));
                    continue;
                }
                _ => {}
            }
            if names[id].is_some() {
                continue;
            }
            if let Node::Call(Func::Sin | Func::Cos, a) = node {
                if let Some((Some(s), Some(c))) = trig.get(a).copied() {
                    let (sn, cn) = (format_ident!("s{}", count), format_ident!("c{}", count));
                    count += 1;
                    let arg = self.expr_of(dag, *a, &names, 4);
                    stmts.push(quote!(let (#sn, #cn) = #arg.sin_cos();));
                    names[s] = Some(quote!(#sn));
                    names[c] = Some(quote!(#cn));
                    continue;
                }
            }
            let shared = uses[id] > 1 || roots.iter().filter(|&&r| r == id).count() > 1;
            if shared {
                let t = format_ident!("t{}", count);
                count += 1;
                let e = self.expr_of(dag, id, &names, 0);
                stmts.push(quote!(let #t = #e;));
                names[id] = Some(quote!(#t));
            }
        }
        let outs = roots
            .iter()
            .map(|&r| self.expr_of(dag, r, &names, 0))
            .collect();
        (quote!(#(#stmts)*), outs)
    }

    /// Tokens of a node, parenthesised when its precedence is below `min` (1 sum, 2 product, 3 unary, 4 method receiver).
    fn expr_of(&self, dag: &Dag, id: Id, names: &[Option<TokenStream>], min: u8) -> TokenStream {
        if let Some(n) = &names[id] {
            let negative_const = matches!(dag.nodes[id], Node::Const(b) if f64::from_bits(b) < 0.0);
            return if negative_const && min >= 3 {
                quote!((#n))
            } else {
                n.clone()
            };
        }
        let (ts, prec) = match &dag.nodes[id] {
            Node::Add(v) => {
                let mut it = v.iter();
                let first = it
                    .next()
                    .map(|&c| self.expr_of(dag, c, names, 1))
                    .unwrap_or_default();
                let mut acc = first;
                for &c in it {
                    if let (Node::Neg(inner), None) = (&dag.nodes[c], &names[c]) {
                        let e = self.expr_of(dag, *inner, names, 2);
                        acc = quote!(#acc - #e);
                    } else if let Some(k) = dag.constant(c).filter(|k| *k < 0.0) {
                        let e = lit(-k);
                        acc = quote!(#acc - #e);
                    } else {
                        let e = self.expr_of(dag, c, names, 2);
                        acc = quote!(#acc + #e);
                    }
                }
                (acc, 1)
            }
            Node::Mul(_) => (TokenStream::new(), 2),
            Node::Neg(a) => {
                let e = self.expr_of(dag, *a, names, 3);
                (quote!(-#e), 3)
            }
            Node::Div(a, b) => {
                let x = self.expr_of(dag, *a, names, 2);
                let y = self.expr_of(dag, *b, names, 3);
                (quote!(#x / #y), 2)
            }
            Node::Powf(a, b) => {
                let x = self.expr_of(dag, *a, names, 4);
                let y = self.expr_of(dag, *b, names, 0);
                (quote!(#x.powf(#y)), 4)
            }
            Node::Call(f, a) => {
                let x = self.expr_of(dag, *a, names, 4);
                let m = format_ident!("{}", f.name());
                (quote!(#x.#m()), 4)
            }
            Node::Var(_) | Node::Const(_) => unreachable!("leaves are always named"),
        };
        // Products are emitted with `*` between factors.
        let ts = if let Node::Mul(v) = &dag.nodes[id] {
            let parts: Vec<TokenStream> =
                v.iter().map(|&c| self.expr_of(dag, c, names, 3)).collect();
            let mut it = parts.into_iter();
            let mut acc = it.next().unwrap_or_default();
            for p in it {
                acc = quote!(#acc * #p);
            }
            acc
        } else {
            ts
        };
        if prec < min {
            quote!((#ts))
        } else {
            ts
        }
    }
}

fn arg_tokens(args: &[Arg], used: &[bool; 5]) -> Vec<TokenStream> {
    args.iter()
        .map(|a| {
            let u = used[*a as usize];
            let (n, ty) = match a {
                Arg::X => ("x", quote!(&nalgebra::SVector<f64, NX>)),
                Arg::Xa => ("xa", quote!(&nalgebra::SVector<f64, NA>)),
                Arg::U => ("u", quote!(&nalgebra::SVector<f64, NU>)),
                Arg::XDot => ("xdot", quote!(&nalgebra::SVector<f64, NX>)),
                Arg::P => ("p", quote!(&Params)),
            };
            let id = if u {
                format_ident!("{}", n)
            } else {
                format_ident!("_{}", n)
            };
            quote!(#id: #ty)
        })
        .collect()
}

fn used_args(dag: &Dag, roots: &[Id], syms: &[Symbol], xdot_base: usize) -> [bool; 5] {
    let mut used = [false; 5];
    for id in dag.reachable(roots) {
        if let Node::Var(k) = dag.nodes[id] {
            let a = if k >= xdot_base {
                Arg::XDot
            } else {
                match syms[k].kind {
                    Kind::Param => Arg::P,
                    Kind::State => Arg::X,
                    Kind::Input => Arg::U,
                    _ => Arg::Xa,
                }
            };
            used[a as usize] = true;
        }
    }
    used
}

fn dims(rows: usize, cols: usize) -> (TokenStream, TokenStream) {
    let r = Literal::usize_unsuffixed(rows);
    let c = Literal::usize_unsuffixed(cols);
    (quote!(#r), quote!(#c))
}

fn matrix_expr(rows: usize, cols: usize, outs: &[TokenStream]) -> (TokenStream, TokenStream) {
    let (r, c) = dims(rows, cols);
    (
        quote!(nalgebra::SMatrix<f64, #r, #c>),
        quote!(nalgebra::SMatrix::<f64, #r, #c>::from_row_slice(&[#(#outs),*])),
    )
}

fn formula_doc(f: &FnDef, syms: &[Symbol]) -> String {
    let mut lines = vec![];
    for (i, e) in f.exprs.iter().enumerate() {
        let text = pretty::full(&pretty::canonical(e, syms), syms);
        if text.len() <= 100 {
            let (r, c) = (i / f.cols, i % f.cols);
            let label = if f.cols == 1 {
                f.row_names.get(r).cloned().unwrap_or_default()
            } else {
                format!(
                    "{}, {}",
                    f.row_names.get(r).cloned().unwrap_or_default(),
                    f.col_names.get(c).cloned().unwrap_or_default()
                )
            };
            if text != "0" {
                lines.push(format!("- `{label}`: `{text}`"));
            }
        }
    }
    if lines.is_empty() {
        String::new()
    } else {
        format!(
            "\n\nEntries (row-major, zeros omitted; long ones left out):\n{}",
            lines.join("\n")
        )
    }
}

/// Builds the generated-function list of a model from its derivation.
pub fn functions(m: &Model, d: &Derivation) -> (Vec<FnDef>, Vec<CheckDef>) {
    let names = |list: &[usize]| {
        list.iter()
            .map(|&k| m.sym_name(k).to_string())
            .collect::<Vec<_>>()
    };
    let st = names(&m.states);
    let inp = names(&m.inputs);
    let outn: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    let ex = |v: &[Term]| v.iter().map(|t| t.expr.clone()).collect::<Vec<_>>();
    let rowmaj = |cols: &[Vec<Term>], rows: usize| {
        (0..rows)
            .flat_map(|i| cols.iter().map(move |c| c[i].expr.clone()))
            .collect::<Vec<_>>()
    };
    let mat = |rows: &[Vec<Term>]| {
        rows.iter()
            .flat_map(|r| r.iter().map(|t| t.expr.clone()))
            .collect::<Vec<_>>()
    };
    let nx = m.states.len();
    let nu = m.inputs.len();
    let mut fs = vec![];
    let mut ck = vec![];
    let mk = |name: &str,
              doc: String,
              args: Vec<Arg>,
              rows: usize,
              cols: usize,
              exprs: Vec<Expr>,
              rn: Vec<String>,
              cn: Vec<String>| FnDef {
        name: name.into(),
        doc,
        args,
        rows,
        cols,
        exprs,
        row_names: rn,
        col_names: cn,
    };
    let chk = |ck: &mut Vec<CheckDef>,
               target: &str,
               ti: usize,
               source: &str,
               si: usize,
               wrt: &'static str,
               along: (&str, usize)| {
        ck.push(CheckDef {
            target: target.into(),
            target_idx: ti,
            source: source.into(),
            source_idx: si,
            wrt,
            along: (along.0.into(), along.1),
        })
    };
    use Arg::*;
    fs.push(mk(
        "f",
        "Drift f(x) of x' = f(x) + G(x) u.".into(),
        vec![X, P],
        nx,
        1,
        ex(&d.f),
        st.clone(),
        vec![],
    ));
    fs.push(mk(
        "g",
        "Input matrix G(x) (column j multiplies input j).".into(),
        vec![X, P],
        nx,
        nu,
        rowmaj(&d.g, nx),
        st.clone(),
        inp.clone(),
    ));
    let xdot: Vec<Expr> = (0..nx)
        .map(|i| {
            let mut ts = vec![d.f[i].expr.clone()];
            for (j, &u) in m.inputs.iter().enumerate() {
                if !d.g[j][i].expr.is_zero_literal() {
                    ts.push(Expr::Mul(vec![d.g[j][i].expr.clone(), Expr::Sym(u)]));
                }
            }
            Expr::Add(ts)
        })
        .collect();
    fs.push(mk(
        "xdot",
        "State derivative x' = f(x) + G(x) u.".into(),
        vec![X, U, P],
        nx,
        1,
        xdot,
        st.clone(),
        vec![],
    ));
    for i in 0..nx {
        for j in 0..nu {
            chk(&mut ck, "g", i * nu + j, "xdot", i, "u", ("unit", j));
        }
    }
    fs.push(mk(
        "h",
        "Outputs y = h(x).".into(),
        vec![X, P],
        nu,
        1,
        ex(&d.h),
        outn.clone(),
        vec![],
    ));
    lin_fns(
        &mut fs,
        &mut ck,
        "",
        &d.plant,
        &outn,
        &inp,
        "x",
        &["f", "g"],
        vec![X, P],
        "plant",
    );
    fs.push(mk("b_dot", "Directional derivative of b along a state velocity: (db/dx) xdot. With xdot = x', this is b'.".into(), vec![X, XDot, P], nu, 1, ex(&d.b_dot), outn.clone(), vec![]));
    fs.push(mk("beta_dot", "Directional derivative of beta along a state velocity: sum_k (dbeta/dx_k) xdot_k. With xdot = x', this is beta'.".into(), vec![X, XDot, P], nu, nu, mat(&d.beta_dot), outn.clone(), inp.clone()));
    for i in 0..nu {
        chk(&mut ck, "b_dot", i, "b", i, "x", ("xdot", 0));
        for j in 0..nu {
            chk(
                &mut ck,
                "beta_dot",
                i * nu + j,
                "beta",
                i * nu + j,
                "x",
                ("xdot", 0),
            );
        }
    }
    if let Some(a) = &d.act {
        let na = m.act_states.len();
        let ma = m.act_inputs.len();
        let ast = names(&m.act_states);
        let ain = names(&m.act_inputs);
        let aout: Vec<String> = m
            .actuators
            .as_ref()
            .map(|x| x.outputs.iter().map(|o| o.name.clone()).collect())
            .unwrap_or_default();
        fs.push(mk(
            "drive",
            "Drive map: plant inputs u = d(x_a) produced by the actuators.".into(),
            vec![Xa, P],
            nu,
            1,
            ex(&a.drive),
            inp.clone(),
            vec![],
        ));
        fs.push(mk(
            "fa",
            "Actuator drift f_a(x_a) of x_a' = f_a(x_a) + G_a(x_a) u_a.".into(),
            vec![Xa, P],
            na,
            1,
            ex(&a.fa),
            ast.clone(),
            vec![],
        ));
        fs.push(mk(
            "ga",
            "Actuator input matrix G_a(x_a).".into(),
            vec![Xa, P],
            na,
            ma,
            rowmaj(&a.ga, na),
            ast.clone(),
            ain.clone(),
        ));
        fs.push(mk(
            "n",
            "N = d drive / d x_a (the paper's eq. 52 for the tri-rotor).".into(),
            vec![Xa, P],
            nu,
            na,
            mat(&a.n),
            inp.clone(),
            ast.clone(),
        ));
        for i in 0..nu {
            for k in 0..na {
                chk(&mut ck, "n", i * na + k, "drive", i, "xa", ("unit", k));
            }
        }
        let mut all_st = st.clone();
        all_st.extend(ast.iter().cloned());
        fs.push(mk(
            "big_f",
            "Drift of plant plus actuators, F(x, x_a) = [f(x) + G(x) d(x_a); f_a(x_a)].".into(),
            vec![X, Xa, P],
            nx + na,
            1,
            ex(&a.big_f),
            all_st.clone(),
            vec![],
        ));
        let big_g: Vec<Expr> = (0..nx + na)
            .flat_map(|i| (0..ma).map(move |j| (i, j)))
            .map(|(i, j)| {
                if i < nx {
                    Expr::int(0)
                } else {
                    a.ga[j][i - nx].expr.clone()
                }
            })
            .collect();
        fs.push(mk(
            "big_g",
            "Input matrix of plant plus actuators, [0; G_a(x_a)].".into(),
            vec![X, Xa, P],
            nx + na,
            ma,
            big_g,
            all_st,
            ain.clone(),
        ));
        lin_fns(
            &mut fs,
            &mut ck,
            "full_",
            &a.full,
            &outn,
            &ain,
            "xxa",
            &["big_f", "big_g"],
            vec![X, Xa, P],
            "full system (plant plus actuators)",
        );
        lin_fns(
            &mut fs,
            &mut ck,
            "act_",
            &a.act,
            &aout,
            &ain,
            "xa",
            &["fa", "ga"],
            vec![Xa, P],
            "actuator subsystem",
        );
        if let Some((c1, c2)) = &a.c1c2 {
            fs.push(mk("c1", "C1(x, x_a) = (db/dx) G + sum_k (dbeta/dx_k) x'_k with x' = f + G d(x_a), so that b_f = C1 u + C2 (eqs. 49-51).".into(), vec![X, Xa, P], nu, nu, mat(c1), outn.clone(), inp.clone()));
            fs.push(mk(
                "c2",
                "C2(x, x_a) = (db/dx) f + beta N f_a (eqs. 49-51).".into(),
                vec![X, Xa, P],
                nu,
                1,
                ex(c2),
                outn.clone(),
                vec![],
            ));
        }
        if let Some((r, j)) = &a.reference {
            fs.push(mk("reference", "Reference map y_a,d = reference(u): the actuator outputs that produce plant input u (inverse of the drive map).".into(), vec![U, P], ma, 1, ex(r), aout.clone(), vec![]));
            fs.push(mk(
                "reference_jacobian",
                "d reference / d u, for y_a,d' = (d reference / d u) u'.".into(),
                vec![U, P],
                ma,
                nu,
                mat(j),
                aout.clone(),
                inp.clone(),
            ));
            for i in 0..ma {
                for jj in 0..nu {
                    chk(
                        &mut ck,
                        "reference_jacobian",
                        i * nu + jj,
                        "reference",
                        i,
                        "u",
                        ("unit", jj),
                    );
                }
            }
        }
    }
    (fs, ck)
}

/// Functions of one linearisation: T, b, beta, and their finite-difference relations.
fn lin_fns(
    fs: &mut Vec<FnDef>,
    ck: &mut Vec<CheckDef>,
    prefix: &str,
    fl: &crate::derive::Fl,
    outn: &[String],
    inn: &[String],
    wrt: &'static str,
    fields: &[&str; 2],
    args: Vec<Arg>,
    what: &str,
) {
    let mut t_exprs = vec![];
    let mut t_names = vec![];
    let mut row_of = vec![];
    for (i, levels) in fl.lie.iter().enumerate() {
        let mut rows = vec![];
        for (k, t) in levels.iter().enumerate() {
            rows.push(t_exprs.len());
            t_exprs.push(t.expr.clone());
            t_names.push(if k == 0 {
                outn[i].clone()
            } else {
                format!("L^{k} {}", outn[i])
            });
        }
        row_of.push(rows);
    }
    let m = fl.b.len();
    let tname = format!("{prefix}t");
    let bname = format!("{prefix}b");
    let betaname = format!("{prefix}beta");
    fs.push(FnDef {
        name: tname.clone(),
        doc: format!("Normal-form coordinates of the {what}: each output and its Lie derivatives L_F^k h_i, k < r_i (relative degrees {:?}).", fl.r),
        args: args.clone(),
        rows: t_exprs.len(),
        cols: 1,
        exprs: t_exprs,
        row_names: t_names,
        col_names: vec![],
    });
    fs.push(FnDef {
        name: bname.clone(),
        doc: format!("Drift b_i = L_F^(r_i) h_i of the {what}, so y^(r) = b + beta u."),
        args: args.clone(),
        rows: m,
        cols: 1,
        exprs: fl.b.iter().map(|t| t.expr.clone()).collect(),
        row_names: outn.to_vec(),
        col_names: vec![],
    });
    fs.push(FnDef {
        name: betaname.clone(),
        doc: format!("Decoupling matrix beta_ij = L_(G_j) L_F^(r_i - 1) h_i of the {what}."),
        args,
        rows: m,
        cols: inn.len(),
        exprs: fl
            .beta
            .iter()
            .flat_map(|r| r.iter().map(|t| t.expr.clone()))
            .collect(),
        row_names: outn.to_vec(),
        col_names: inn.to_vec(),
    });
    let along_f = format!("col:{}", fields[0]);
    let along_g = format!("col:{}", fields[1]);
    for (i, rows) in row_of.iter().enumerate() {
        for w in rows.windows(2) {
            ck.push(CheckDef {
                target: tname.clone(),
                target_idx: w[1],
                source: tname.clone(),
                source_idx: w[0],
                wrt,
                along: (along_f.clone(), 0),
            });
        }
        let last = *rows.last().unwrap_or(&0);
        ck.push(CheckDef {
            target: bname.clone(),
            target_idx: i,
            source: tname.clone(),
            source_idx: last,
            wrt,
            along: (along_f.clone(), 0),
        });
        for j in 0..inn.len() {
            ck.push(CheckDef {
                target: betaname.clone(),
                target_idx: i * inn.len() + j,
                source: tname.clone(),
                source_idx: last,
                wrt,
                along: (along_g.clone(), j),
            });
        }
    }
}

/// Product form of a factored determinant.
fn det_expr(det: &Det) -> Expr {
    let mut ts = vec![Expr::Num(det.coefficient, String::new())];
    for f in &det.factors {
        ts.push(Expr::Pow(
            Box::new(f.expr.clone()),
            Box::new(Expr::int(f.exponent)),
        ));
    }
    Expr::Mul(ts)
}

/// The singular set of a determinant in words.
pub fn singular_set(det: &Det, syms: &[Symbol]) -> String {
    let parts: Vec<String> = det
        .singular_factors()
        .map(|f| format!("{} = 0", pretty::pretty(&f.expr, syms, 120)))
        .collect();
    if parts.is_empty() {
        "never singular (no state-dependent factor of det beta can vanish; parameter factors must be nonzero)".into()
    } else {
        parts.join(" or ")
    }
}

/// Factored determinant as text.
pub fn det_text(det: &Det, syms: &[Symbol]) -> String {
    let mut s = format!("{:e}", det.coefficient);
    for f in &det.factors {
        let t = pretty::pretty(&f.expr, syms, 120);
        let t = if matches!(f.expr, Expr::Sym(_) | Expr::Call(..)) {
            t
        } else {
            format!("({t})")
        };
        if f.exponent == 1 {
            s.push_str(&format!(" * {t}"));
        } else {
            s.push_str(&format!(" * {t}^{}", f.exponent));
        }
    }
    s
}

/// Emits one model module.
pub fn emit(m: &Model, d: &Derivation, spec_path: &str) -> Emitted {
    let (fns, checks) = functions(m, d);
    let syms = {
        let mut s = m.syms.clone();
        for k in &m.states {
            s.push(Symbol {
                name: format!("{}_dot", m.sym_name(*k)),
                kind: Kind::Def,
                desc: String::new(),
                default: 0.0,
                line: 0,
            });
        }
        s
    };
    let body = Body {
        syms: &syms,
        m,
        xdot_base: m.syms.len(),
    };
    let mut items = vec![];
    let mut ops = vec![];
    let mut dispatch = vec![];
    let mut infos = vec![];
    for (idx, f) in fns.iter().enumerate() {
        // perf: b_dot and beta_dot by forward mode on the DAG of b and beta (codegen/src/chain.rs).
        let (dag, roots) = crate::chain::directional(&f.name, m, d).unwrap_or_else(|| {
            let mut dag = Dag::default();
            let roots: Vec<Id> = f.exprs.iter().map(|e| dag.add_expr(e)).collect();
            (dag, roots)
        });
        ops.push(OpCount {
            name: f.name.clone(),
            before: f.exprs.iter().map(tree_op_count).sum(),
            after: dag.op_count(&roots),
        });
        let used = used_args(&dag, &roots, &syms, m.syms.len());
        let (stmts, outs) = body.lower(&dag, &roots);
        let (ty, value) = matrix_expr(f.rows, f.cols, &outs);
        let name = format_ident!("{}", f.name);
        let args = arg_tokens(&f.args, &used);
        let doc = format!(
            "{}\n\nShape {} x {}{}.{}\n\nSource: {spec_path}",
            f.doc,
            f.rows,
            f.cols,
            if f.cols == 1 {
                String::new()
            } else {
                " (row-major)".into()
            },
            formula_doc(f, &syms)
        );
        items.push(quote! {
            #[doc = #doc]
            #[inline]
            pub fn #name(#(#args),*) -> #ty {
                #stmts
                #value
            }
        });
        let call_args: Vec<TokenStream> = f.args.iter().map(|a| a.typed_from_args()).collect();
        let i = Literal::usize_unsuffixed(idx);
        // Row-major into `out`.
        let write = quote! {
            let r = #name(#(#call_args),*);
            for (k, o) in out.iter_mut().enumerate().take(r.len()) {
                *o = r[(k / r.ncols(), k % r.ncols())];
            }
        };
        dispatch.push(quote!(#i => { #write }));
        let fname = &f.name;
        let (r, c) = (
            Literal::usize_unsuffixed(f.rows),
            Literal::usize_unsuffixed(f.cols),
        );
        let argnames: Vec<&str> = f.args.iter().map(|a| a.name()).collect();
        let fdoc = &f.doc;
        infos.push(quote!(crate::FnInfo { name: #fname, doc: #fdoc, rows: #r, cols: #c, args: &[#(#argnames),*] }));
    }
    // Combined b and beta share their common subexpressions; the laws use them.
    let mut law_items = vec![];
    let mut laws_info = vec![];
    let mut law_dispatch = vec![];
    let n_fns = fns.len();
    let mut extra_idx = n_fns;
    let mut solve_sizes = std::collections::BTreeSet::new();
    let mut add_law = |prefix: &str,
                       fl: &crate::derive::Fl,
                       state_args: Vec<Arg>,
                       what: &str,
                       singular: String,
                       items: &mut Vec<TokenStream>| {
        // perf: the full system's b and beta by the chain rule where it applies (codegen/src/chain.rs).
        let chained = (prefix == "full_").then(|| crate::chain::full_b_beta(m, d)).flatten();
        let (dag, roots) = chained.unwrap_or_else(|| {
            let mut dag = Dag::default();
            let roots: Vec<Id> =
                fl.b.iter()
                    .chain(fl.beta.iter().flatten())
                    .map(|t| dag.add_expr(&t.expr))
                    .collect();
            (dag, roots)
        });
        let mut args = state_args.clone();
        args.push(Arg::P);
        let used = used_args(&dag, &roots, &syms, m.syms.len());
        let (stmts, outs) = body.lower(&dag, &roots);
        let mrows = fl.b.len();
        let mcols = fl.beta.first().map_or(0, |r| r.len());
        let (bty, bval) = matrix_expr(mrows, 1, &outs[..mrows]);
        let (_, betaval) = matrix_expr(mrows, mcols, &outs[mrows..]);
        let (r, c) = dims(mrows, mcols);
        let bb = format_ident!("{}b_beta", prefix);
        let argt = arg_tokens(&args, &used);
        let doc = doc_text(&format!("b and beta of the {what} evaluated together (shared subexpressions).\n\nSource: {spec_path}"));
        ops.push(OpCount {
            name: format!("{prefix}b_beta"),
            before: fl
                .b
                .iter()
                .chain(fl.beta.iter().flatten())
                .map(|t| tree_op_count(&t.expr))
                .sum(),
            after: dag.op_count(&roots),
        });
        let sing = singular.clone();
        // perf: unrolled LU per law size (codegen/src/lu.rs); emitted once per size below.
        let solve = crate::lu::solve_path(mrows);
        solve_sizes.insert(mrows);
        items.push(quote! {
            #[doc = #doc]
            #[inline]
            pub fn #bb(#(#argt),*) -> (#bty, nalgebra::SMatrix<f64, #r, #c>) {
                #stmts
                (#bval, #betaval)
            }
        });
        let all: Vec<TokenStream> = args
            .iter()
            .map(|a| match a {
                Arg::X => quote!(x),
                Arg::Xa => quote!(xa),
                Arg::U => quote!(u),
                Arg::XDot => quote!(xdot),
                Arg::P => quote!(p),
            })
            .collect();
        let sig = arg_tokens(&args, &[true; 5]);
        let law = format_ident!("{}law", prefix);
        let alpha = format_ident!("{}alpha", prefix);
        let margin = format_ident!("{}singularity_margin", prefix);
        let law_doc = doc_text(&format!("Feedback-linearising law of the {what}: the input u with beta u = v - b, so that y^(r) = v.\n\nReturns an error instead of NaN where beta is numerically singular (LU pivot ratio below [`crate::SINGULARITY_TOLERANCE`]) or not finite.\n\nSingular set: {sing}.\n\nSource: {spec_path}"));
        let alpha_doc = doc_text(&format!("alpha = -beta^-1 b of the {what} (the law at v = 0; the paper writes u = alpha + beta^-1 v).\n\nSingular set: {sing}."));
        let margin_doc = doc_text(&format!("Scale-free distance of the {what}'s beta from singularity: smallest over largest LU pivot magnitude of the row-equilibrated beta (0 when singular).\n\nSingular set: {sing}."));
        items.push(quote! {
            #[doc = #law_doc]
            pub fn #law(#(#sig,)* v: &nalgebra::SVector<f64, #r>) -> Result<nalgebra::SVector<f64, #c>, crate::LawError> {
                let (b, beta) = #bb(#(#all),*);
                #solve(&beta, &(v - b))
            }
            #[doc = #alpha_doc]
            pub fn #alpha(#(#sig),*) -> Result<nalgebra::SVector<f64, #c>, crate::LawError> {
                let (b, beta) = #bb(#(#all),*);
                #solve(&beta, &(-b))
            }
            #[doc = #margin_doc]
            pub fn #margin(#(#sig),*) -> f64 {
                crate::margin(&#bb(#(#all),*).1)
            }
        });
        let call_args: Vec<TokenStream> = args.iter().map(|a| a.typed_from_args()).collect();
        for (kind, fname) in [
            ("law", law.clone()),
            ("alpha", alpha.clone()),
            ("singularity_margin", margin.clone()),
        ] {
            let i = Literal::usize_unsuffixed(extra_idx);
            extra_idx += 1;
            let body = match kind {
                "law" => quote! {
                    let v = nalgebra::SVector::<f64, #r>::from_column_slice(&a.v[..#r]);
                    let u = #fname(#(#call_args,)* &v)?;
                    out[..#c].copy_from_slice(u.as_slice());
                },
                "alpha" => quote! {
                    let u = #fname(#(#call_args),*)?;
                    out[..#c].copy_from_slice(u.as_slice());
                },
                _ => quote!(out[0] = #fname(#(#call_args),*);),
            };
            law_dispatch.push(quote!(#i => { #body }));
            let name = format!("{prefix}{kind}");
            let rows = if kind == "singularity_margin" {
                1
            } else {
                mcols
            };
            let rl = Literal::usize_unsuffixed(rows);
            let mut argn: Vec<&str> = args.iter().map(|a| a.name()).collect();
            if kind == "law" {
                argn.push("v");
            }
            let d = match kind {
                "law" => "feedback-linearising law u = beta^-1 (v - b)",
                "alpha" => "alpha = -beta^-1 b",
                _ => "scale-free singularity margin of beta",
            };
            laws_info.push(quote!(crate::FnInfo { name: #name, doc: #d, rows: #rl, cols: 1, args: &[#(#argn),*] }));
        }
    };
    add_law(
        "",
        &d.plant,
        vec![Arg::X],
        "plant",
        singular_set(&d.plant.det, &syms),
        &mut law_items,
    );
    if let Some(a) = &d.act {
        add_law(
            "full_",
            &a.full,
            vec![Arg::X, Arg::Xa],
            "full system (plant plus actuators)",
            singular_set(&a.full.det, &syms),
            &mut law_items,
        );
        add_law(
            "act_",
            &a.act,
            vec![Arg::Xa],
            "actuator subsystem",
            singular_set(&a.act.det, &syms),
            &mut law_items,
        );
    }
    // perf: the unrolled solves the laws call.
    law_items.extend(
        solve_sizes
            .iter()
            .filter(|&&n| n <= crate::lu::MAX_UNROLLED)
            .map(|&n| crate::lu::solve_tokens(n, &crate::lu::solve_name(n))),
    );
    // Determinants from their factored forms.
    let mut det_items = vec![];
    let mut dets = vec![("det_beta", &d.plant.det, vec![Arg::X, Arg::P], "plant")];
    if let Some(a) = &d.act {
        dets.push((
            "full_det_beta",
            &a.full.det,
            vec![Arg::X, Arg::Xa, Arg::P],
            "full system",
        ));
        dets.push((
            "act_det_beta",
            &a.act.det,
            vec![Arg::Xa, Arg::P],
            "actuator subsystem",
        ));
    }
    for (name, det, args, what) in dets {
        let e = det_expr(det);
        let mut dag = Dag::default();
        let root = dag.add_expr(&e);
        ops.push(OpCount {
            name: name.into(),
            before: tree_op_count(&det.expr),
            after: dag.op_count(&[root]),
        });
        let used = used_args(&dag, &[root], &syms, m.syms.len());
        let (stmts, outs) = body.lower(&dag, &[root]);
        let o = &outs[0];
        let id = format_ident!("{}", name);
        let argt = arg_tokens(&args, &used);
        let doc = doc_text(&format!("det beta of the {what}, from its factored form: {}.\n\nSingular set: {}.\n\nSource: {spec_path}", det_text(det, &syms), singular_set(det, &syms)));
        det_items.push(quote! {
            #[doc = #doc]
            pub fn #id(#(#argt),*) -> f64 {
                #stmts
                #o
            }
        });
        let i = Literal::usize_unsuffixed(extra_idx);
        extra_idx += 1;
        let call_args: Vec<TokenStream> = args.iter().map(|a| a.typed_from_args()).collect();
        law_dispatch.push(quote!(#i => { out[0] = #id(#(#call_args),*); }));
        let argn: Vec<&str> = args.iter().map(|a| a.name()).collect();
        let dd = format!("determinant of the {what}'s decoupling matrix");
        laws_info.push(
            quote!(crate::FnInfo { name: #name, doc: #dd, rows: 1, cols: 1, args: &[#(#argn),*] }),
        );
    }

    // Module header: dimensions, names, parameters.
    let nx = Literal::usize_unsuffixed(m.states.len());
    let nu = Literal::usize_unsuffixed(m.inputs.len());
    let na = Literal::usize_unsuffixed(m.act_states.len());
    let nua = Literal::usize_unsuffixed(m.act_inputs.len());
    let strs = |list: &[usize]| {
        list.iter()
            .map(|&k| m.sym_name(k).to_string())
            .collect::<Vec<_>>()
    };
    let descs = |list: &[usize]| {
        list.iter()
            .map(|&k| m.syms[k].desc.clone())
            .collect::<Vec<_>>()
    };
    let (sn, sd, inn, ind, an, ad, ain, aind) = (
        strs(&m.states),
        descs(&m.states),
        strs(&m.inputs),
        descs(&m.inputs),
        strs(&m.act_states),
        descs(&m.act_states),
        strs(&m.act_inputs),
        descs(&m.act_inputs),
    );
    let outn: Vec<String> = m.outputs.iter().map(|o| o.name.clone()).collect();
    let outd: Vec<String> = m.outputs.iter().map(|o| o.text.clone()).collect();
    let aoutn: Vec<String> = m
        .actuators
        .as_ref()
        .map(|a| a.outputs.iter().map(|o| o.name.clone()).collect())
        .unwrap_or_default();
    let pn = strs(&m.params);
    let pdef: Vec<TokenStream> = m.params.iter().map(|&k| lit(m.syms[k].default)).collect();
    let pfields: Vec<Ident> = m.params.iter().map(|&k| ident(m.sym_name(k))).collect();
    let pdocs: Vec<String> = m
        .params
        .iter()
        .map(|&k| {
            format!(
                "Parameter `{}` (spec default {}; models/{}.toml line {}).",
                m.sym_name(k),
                m.syms[k].default,
                m.name,
                m.syms[k].line
            )
        })
        .collect();
    let pidx: Vec<Literal> = (0..m.params.len()).map(Literal::usize_unsuffixed).collect();
    let np = Literal::usize_unsuffixed(m.params.len());
    // A model without parameters never reads the slice.
    let p_arg = if m.params.is_empty() {
        format_ident!("_p")
    } else {
        format_ident!("p")
    };
    let r: Vec<Literal> = d
        .plant
        .r
        .iter()
        .map(|&x| Literal::usize_unsuffixed(x))
        .collect();
    let (rf, ra, has_act) = match &d.act {
        Some(a) => (
            a.full
                .r
                .iter()
                .map(|&x| Literal::usize_unsuffixed(x))
                .collect::<Vec<_>>(),
            a.act
                .r
                .iter()
                .map(|&x| Literal::usize_unsuffixed(x))
                .collect::<Vec<_>>(),
            true,
        ),
        None => (vec![], vec![], false),
    };
    let has_c = d.act.as_ref().is_some_and(|a| a.c1c2.is_some());
    let has_ref = d.act.as_ref().is_some_and(|a| a.reference.is_some());
    let plant_sing = singular_set(&d.plant.det, &syms);
    let full_sing = d
        .act
        .as_ref()
        .map(|a| singular_set(&a.full.det, &syms))
        .unwrap_or_default();
    let plant_det = det_text(&d.plant.det, &syms);
    let full_det = d
        .act
        .as_ref()
        .map(|a| det_text(&a.full.det, &syms))
        .unwrap_or_default();
    let zd = Literal::usize_unsuffixed(d.plant.zero_dynamics_dim());
    let zdf = Literal::usize_unsuffixed(d.act.as_ref().map_or(0, |a| a.full.zero_dynamics_dim()));
    let ck: Vec<TokenStream> = checks
        .iter()
        .map(|c| {
            let (t, ti, s, si, w, al, ai) = (&c.target, c.target_idx, &c.source, c.source_idx, c.wrt, &c.along.0, c.along.1);
            quote!(crate::Check { target: #t, target_idx: #ti, source: #s, source_idx: #si, wrt: #w, along: #al, along_idx: #ai })
        })
        .collect();
    let name = &m.name;
    let mdoc = format!(
        "Model `{}` generated from `{spec_path}`.\n\n{}\n\n- states ({}): {}\n- inputs ({}): {}\n- outputs: {}\n- parameters: {}\n- relative degrees {:?}, zero dynamics of dimension {}\n- det beta = {plant_det}\n- singular set of the plant law: {plant_sing}{}",
        m.name,
        m.doc,
        m.states.len(),
        sn.iter().zip(&sd).map(|(a, b)| format!("`{a}` {b}")).collect::<Vec<_>>().join(", "),
        m.inputs.len(),
        inn.iter().zip(&ind).map(|(a, b)| format!("`{a}` {b}")).collect::<Vec<_>>().join(", "),
        outn.iter().zip(&outd).map(|(a, b)| format!("`{a} = {b}`")).collect::<Vec<_>>().join(", "),
        m.params.iter().map(|&k| format!("`{}` = {}", m.sym_name(k), m.syms[k].default)).collect::<Vec<_>>().join(", "),
        d.plant.r,
        d.plant.zero_dynamics_dim(),
        match &d.act {
            Some(a) => format!(
                "\n- actuator states: {}\n- actuator inputs: {}\n- full-system relative degrees {:?}; det beta_f = {full_det}\n- singular set of the classical (full-system) law: {full_sing}",
                an.iter().zip(&ad).map(|(a, b)| format!("`{a}` {b}")).collect::<Vec<_>>().join(", "),
                ain.iter().zip(&aind).map(|(a, b)| format!("`{a}` {b}")).collect::<Vec<_>>().join(", "),
                a.full.r
            ),
            None => String::new(),
        }
    );
    let tokens = quote! {
        /// Number of plant states.
        pub const NX: usize = #nx;
        /// Number of plant inputs (and outputs).
        pub const NU: usize = #nu;
        /// Number of actuator states (0 without actuators).
        pub const NA: usize = #na;
        /// Number of actuator inputs (0 without actuators).
        pub const NUA: usize = #nua;
        /// Number of parameters.
        pub const NP: usize = #np;
        /// State names, in spec order.
        pub const STATE_NAMES: [&str; NX] = [#(#sn),*];
        /// State descriptions with units.
        pub const STATE_DESCRIPTIONS: [&str; NX] = [#(#sd),*];
        /// Plant input names.
        pub const INPUT_NAMES: [&str; NU] = [#(#inn),*];
        /// Plant input descriptions with units.
        pub const INPUT_DESCRIPTIONS: [&str; NU] = [#(#ind),*];
        /// Output names.
        pub const OUTPUT_NAMES: [&str; NU] = [#(#outn),*];
        /// Output expressions as written in the spec.
        pub const OUTPUT_DESCRIPTIONS: [&str; NU] = [#(#outd),*];
        /// Actuator state names.
        pub const ACTUATOR_STATE_NAMES: [&str; NA] = [#(#an),*];
        /// Actuator state descriptions.
        pub const ACTUATOR_STATE_DESCRIPTIONS: [&str; NA] = [#(#ad),*];
        /// Actuator input names.
        pub const ACTUATOR_INPUT_NAMES: [&str; NUA] = [#(#ain),*];
        /// Actuator output names (what the inner loop tracks).
        pub const ACTUATOR_OUTPUT_NAMES: [&str; NUA] = [#(#aoutn),*];
        /// Parameter names.
        pub const PARAM_NAMES: [&str; NP] = [#(#pn),*];
        /// Relative degree of each output (plant).
        pub const RELATIVE_DEGREES: [usize; NU] = [#(#r),*];
        /// Parameters of the model, defaults from the spec.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct Params {
            #(#[doc = #pdocs] pub #pfields: f64,)*
        }
        impl Default for Params {
            fn default() -> Self {
                Params { #(#pfields: #pdef,)* }
            }
        }
        impl Params {
            /// Parameters from a slice in spec order.
            pub fn from_slice(#p_arg: &[f64]) -> Self {
                Params { #(#pfields: p[#pidx],)* }
            }
            /// Parameters as an array in spec order.
            pub fn to_array(&self) -> [f64; NP] {
                [#(self.#pfields),*]
            }
        }
        #(#items)*
        #(#law_items)*
        #(#det_items)*
        /// This model in the registry.
        pub struct ThisModel;
        /// The registry entry.
        pub static MODEL: ThisModel = ThisModel;
        static INFO: crate::ModelInfo = crate::ModelInfo {
            name: #name,
            doc: #mdoc,
            spec_path: #spec_path,
            state_names: &STATE_NAMES,
            state_descriptions: &STATE_DESCRIPTIONS,
            input_names: &INPUT_NAMES,
            input_descriptions: &INPUT_DESCRIPTIONS,
            output_names: &OUTPUT_NAMES,
            actuator_state_names: &ACTUATOR_STATE_NAMES,
            actuator_input_names: &ACTUATOR_INPUT_NAMES,
            actuator_output_names: &ACTUATOR_OUTPUT_NAMES,
            param_names: &PARAM_NAMES,
            param_defaults: &[#(#pdef),*],
            relative_degrees: &RELATIVE_DEGREES,
            full_relative_degrees: &[#(#rf),*],
            actuator_relative_degrees: &[#(#ra),*],
            has_actuators: #has_act,
            has_c1c2: #has_c,
            has_reference: #has_ref,
            zero_dynamics_dim: #zd,
            full_zero_dynamics_dim: #zdf,
            det_beta_factored: #plant_det,
            singular_set: #plant_sing,
            full_det_beta_factored: #full_det,
            full_singular_set: #full_sing,
            functions: &[#(#infos,)* #(#laws_info),*],
            checks: &[#(#ck),*],
        };
        impl crate::Model for ThisModel {
            fn info(&self) -> &'static crate::ModelInfo {
                &INFO
            }
            fn call(&self, which: usize, a: &crate::Args<'_>, out: &mut [f64]) -> Result<(), crate::LawError> {
                match which {
                    #(#dispatch)*
                    #(#law_dispatch)*
                    _ => return Err(crate::LawError::UnknownFunction(which)),
                }
                Ok(())
            }
        }
    };
    Emitted {
        tokens,
        module_doc: mdoc,
        ops,
    }
}
