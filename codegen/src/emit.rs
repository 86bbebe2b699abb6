//! Sixth pipeline stage: the Rust tokens of one model module, one function per item kind of the [`Plan`]: dimension consts and names,
//! `Params`, the matrix functions, `b_beta`, the laws, the determinants, and (unless standalone) the [`feedlin_model::Model`] table,
//! where each item, its dispatch arm and its table entry are produced from the same plan entry.
//!
//! [`Options`] select the float type, standalone output (everything the laws need inside the file, no feedlin crate) and `no_std` (libm).
//!
//! A model with the two-stage kernels also gets `pub mod lanes` (`lane_module`): the functions its kernels call, emitted again with
//! every value a `feedlin_model::F2` (two runs' values in one register, each lane the f64 function's bits), for campaigns that step
//! two runs at once.

use crate::zero_dynamics::{Analysis, ZeroDynamics};
use crate::derive::Derivation;
use crate::expr::{Func, SymId};
use crate::ident::{ident, printable};
use crate::lower::{Lowered, LoweredPlan};
use crate::model::{Kind, Model, Symbol};
use crate::optimize::{Dag, Id, Node};
use crate::plan::{
    describe, det_text, linearisation, singular_set, state_args, Arg, Check, FnDef, Function, Item,
    Plan, System,
};
use crate::pretty;
use proc_macro2::{Ident, Literal, TokenStream};
use quote::{format_ident, quote};

/// The float type of the emitted laws.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Float {
    #[default]
    F64,
    /// Single precision, for microcontrollers with a single-precision FPU; implies standalone output.
    F32,
}

impl std::str::FromStr for Float {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "f64" => Ok(Float::F64),
            "f32" => Ok(Float::F32),
            _ => Err(format!("unknown float type `{s}` (expected f64 or f32)")),
        }
    }
}

/// What kind of module to emit.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Options {
    pub float: Float,
    /// Everything the laws need (the error type, the guarded solve) inside the file; no feedlin crate and no `Model` table.
    pub standalone: bool,
    /// Only `core` and `libm` (no `std::` paths, no inherent float methods that need std).
    pub no_std: bool,
    /// Derive serde's Serialize/Deserialize on `Params`: `Some("")` always, `Some(feature)` behind `cfg_attr(feature = ...)`.
    pub serde: Option<String>,
}

impl Options {
    /// True when the module carries its own error type and solve.
    pub fn self_contained(&self) -> bool {
        self.standalone || self.float == Float::F32
    }

    /// True for output meant to be vendored (standalone, f32 or no_std): the file is a module of its own (`mod NAME;`), so it carries
    /// its documentation and lint allowances as inner attributes, and the include file declares it with `#[path]` (an `include!`d
    /// file cannot hold inner attributes).
    pub fn own_module(&self) -> bool {
        self.self_contained() || self.no_std
    }
}

/// Everything the emitter produces for one model.
pub struct Emitted {
    pub tokens: TokenStream,
    /// Documentation of the module (goes on its `mod` item, since an included file cannot hold inner attributes; an own module also
    /// carries it inside, see [`Options::own_module`]).
    pub module_doc: String,
    /// True when the module implements `feedlin_model::Model` (has `MODEL`).
    pub has_model: bool,
    /// True when the tokens start with the module's inner attributes ([`Options::own_module`]).
    pub own_module: bool,
}

/// Doc attributes, one per line with a leading space, so they render as `/// line` comments.
pub fn docs(s: &str) -> TokenStream {
    let lines = doc_lines(s);
    quote!(#(#[doc = #lines])*)
}

/// The text of doc attributes: one per line, with a leading space.
fn doc_lines(s: &str) -> Vec<String> {
    // Control and bidi characters are escaped, so spec text cannot end a comment or reorder what a reviewer sees.
    printable(s, true)
        .lines()
        .map(|l| {
            if l.is_empty() {
                String::new()
            } else {
                format!(" {l}")
            }
        })
        .collect()
}

/// The inner attributes of a file that is a module of its own: its documentation (`//!`) and the lints that spec names and generated
/// bodies trip in a crate that vendors it as `mod NAME;` (under `-D warnings` too). Spec names keep their case (`Ix`, `M`), and a
/// firmware crate uses a few of the functions, so the rest must not be dead code to it; clippy's style lints do not fit generated code.
fn own_module_attributes(module_doc: &str) -> TokenStream {
    let lines = doc_lines(module_doc);
    quote! {
        #(#![doc = #lines])*
        #![allow(
            non_snake_case,
            dead_code,
            clippy::all,
            reason = "generated code: spec names keep their case, a crate uses some of the functions, long expressions"
        )]
    }
}

fn lit(v: f64) -> TokenStream {
    let l = Literal::f64_unsuffixed(v.abs());
    if v < 0.0 {
        quote!(-#l)
    } else {
        quote!(#l)
    }
}

/// The libm name of a function (f64; the f32 one adds `f`).
fn libm_base(f: Func) -> &'static str {
    match f {
        Func::Sin => "sin",
        Func::Cos => "cos",
        Func::Tan => "tan",
        Func::Exp => "exp",
        Func::Log => "log",
        Func::Sqrt => "sqrt",
        Func::Atan => "atan",
        Func::Sinh => "sinh",
        Func::Cosh => "cosh",
        Func::Tanh => "tanh",
    }
}

/// Emission context: the model's symbols and the options' tokens.
struct Cx<'a> {
    syms: &'a [Symbol],
    m: &'a Model,
    d: &'a Derivation,
    /// `f64` or `f32`.
    ft: TokenStream,
    /// Path of nalgebra (the crate, or feedlin-model's re-export brought in by a `use`).
    na: TokenStream,
    /// Prefix of the error type and solve: `::feedlin_model::` or nothing (self-contained).
    iface: TokenStream,
    libm: bool,
    f32: bool,
    spec_path: &'a str,
    /// Set when a function calls `sincos_lanes`, so that the module gets the helper (codegen/src/lanes.rs).
    lanes_used: std::cell::Cell<bool>,
    /// Two-lane output (`pub mod lanes`, [`lane_module`]): every value an `F2`, vectors and matrices plain arrays, transcendental
    /// functions lane by lane with std's (so each lane has the f64 function's bits).
    lanes: bool,
}

impl Cx<'_> {
    /// The f64 function a two-lane value maps lane by lane: `f64::STD` with std, `libm::LIBM` for no_std output.
    fn lane_fn(&self, std: &str, libm: &str) -> TokenStream {
        if self.libm {
            let f = format_ident!("{}", libm);
            quote!(libm::#f)
        } else {
            let f = format_ident!("{}", std);
            quote!(f64::#f)
        }
    }

    fn libm_name(&self, base: &str) -> Ident {
        format_ident!("{}{}", base, if self.f32 { "f" } else { "" })
    }

    /// `let (s, c) = ...` for a shared sine and cosine of a computed argument (or of any argument in f32).
    fn sin_cos(
        &self,
        sn: &Ident,
        cn: &Ident,
        dag: &Dag,
        a: Id,
        names: &[Option<TokenStream>],
    ) -> TokenStream {
        if self.libm && !self.lanes {
            let arg = self.expr_of(dag, a, names, 0);
            let f = self.libm_name("sincos");
            quote!(let (#sn, #cn) = libm::#f(#arg);)
        } else if self.lanes {
            let arg = self.expr_of(dag, a, names, 4);
            let f = self.lane_fn("sin_cos", "sincos");
            quote!(let (#sn, #cn) = #arg.map_pair(#f);)
        } else {
            let arg = self.expr_of(dag, a, names, 4);
            quote!(let (#sn, #cn) = #arg.sin_cos();)
        }
    }

    fn vector(&self, n: TokenStream) -> TokenStream {
        let (na, ft) = (&self.na, &self.ft);
        if self.lanes {
            return quote!([#ft; #n]);
        }
        quote!(#na::SVector<#ft, #n>)
    }

    fn matrix(&self, r: usize, c: usize) -> TokenStream {
        let (na, ft) = (&self.na, &self.ft);
        let (r, c) = (Literal::usize_unsuffixed(r), Literal::usize_unsuffixed(c));
        if self.lanes {
            return quote!([[#ft; #c]; #r]);
        }
        quote!(#na::SMatrix<#ft, #r, #c>)
    }

    /// Statements that compute `roots` into zero-initialised matrices of the given (rows, cols), row-major in root order, assigning each entry as soon as it is computed
    /// (entries that are the constant 0 are not assigned); and the matrices' names, in order.
    fn fill(
        &self,
        dag: &Dag,
        roots: &[Id],
        shapes: &[(usize, usize)],
    ) -> (TokenStream, Vec<TokenStream>) {
        let (mut decls, mut names, mut targets) = (vec![], vec![], vec![]);
        let mut at = 0;
        for (k, &(r, c)) in shapes.iter().enumerate() {
            let m = format_ident!("m{}", k);
            let ty = self.matrix(r, c);
            // An all-zero matrix (a structurally zero b_dot, say) is never assigned.
            let assigned = roots[at..at + r * c]
                .iter()
                .any(|&x| dag.constant(x) != Some(0.0));
            at += r * c;
            let zeros = if self.lanes {
                let (ft, rl, cl) = (
                    &self.ft,
                    Literal::usize_unsuffixed(r),
                    Literal::usize_unsuffixed(c),
                );
                quote!([[#ft::ZERO; #cl]; #rl])
            } else {
                quote!(<#ty>::zeros())
            };
            decls.push(if assigned {
                quote!(let mut #m = #zeros;)
            } else {
                quote!(let #m = #zeros;)
            });
            names.push(quote!(#m));
            for i in 0..r {
                for j in 0..c {
                    let (il, jl) = (Literal::usize_unsuffixed(i), Literal::usize_unsuffixed(j));
                    targets.push(if self.lanes {
                        quote!(#m[#il][#jl])
                    } else {
                        quote!(#m[(#il, #jl)])
                    });
                }
            }
        }
        let targets: Vec<Option<TokenStream>> = targets
            .into_iter()
            .zip(roots)
            .map(|(t, &r)| (dag.constant(r) != Some(0.0)).then_some(t))
            .collect();
        let body = self.lower_into(dag, roots, &targets);
        (quote!(#(#decls)* #body), names)
    }

    /// Typed parameters of a signature; unused ones get a leading underscore.
    fn params(&self, args: &[Arg], used: &[bool; 7]) -> Vec<TokenStream> {
        args.iter()
            .map(|&a| {
                let ty = match a {
                    Arg::X | Arg::Xdot => self.vector(quote!(NX)),
                    Arg::Xa => self.vector(quote!(NA)),
                    Arg::U => self.vector(quote!(NU)),
                    Arg::V => self.vector(quote!(NU)),
                    Arg::P | Arg::Out => quote!(Params),
                };
                let id = if used[a as usize] {
                    format_ident!("{}", a.name())
                } else {
                    format_ident!("_{}", a.name())
                };
                quote!(#id: &#ty)
            })
            .collect()
    }

    /// Arguments of a typed call from the slice-level `a: &Args` (lengths checked).
    fn slice_args(&self, args: &[Arg]) -> Vec<TokenStream> {
        args.iter()
            .map(|&a| {
                let n = match a {
                    Arg::X | Arg::Xdot => quote!(NX),
                    Arg::Xa => quote!(NA),
                    Arg::U | Arg::V => quote!(NU),
                    Arg::P | Arg::Out => return quote!(&params_from(a.p)?),
                };
                let arg = arg_tokens(a);
                quote!(&a.vector::<#n>(#arg)?)
            })
            .collect()
    }
}

impl Cx<'_> {
    /// Local variable bound to symbol k.
    fn local(&self, k: SymId) -> Ident {
        let s = &self.syms[k];
        if s.kind == Kind::StateRate {
            return format_ident!("xd_{}", self.m.sym_name(self.m.states[self.rate_index(k)]));
        }
        let prefix = match s.kind {
            Kind::Param => "p",
            Kind::State => "x",
            Kind::Input => "u",
            Kind::ActState => "a",
            _ => "w",
        };
        format_ident!("{}_{}", prefix, s.name)
    }

    /// Position of a state-rate symbol in x'.
    fn rate_index(&self, k: SymId) -> usize {
        self.d
            .xdot_syms
            .iter()
            .position(|&j| j == k)
            .expect("a state rate of this derivation")
    }

    fn binding(&self, k: SymId) -> TokenStream {
        let l = self.local(k);
        let s = &self.syms[k];
        if s.kind == Kind::StateRate {
            let i = Literal::usize_unsuffixed(self.rate_index(k));
            return quote!(let #l = xdot[#i];);
        }
        let pos = |list: &[SymId]| {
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

    /// Statements computing the roots, and the expression of each root; nodes used more than once become `let` temporaries; in f64 the sin and
    /// cos of every input angle come from one `sincos_lanes` call after the loads ([`Cx::lanes_call`]), and sin/cos of one computed argument use one `sin_cos`.
    fn lower(&self, dag: &Dag, roots: &[Id]) -> (TokenStream, Vec<TokenStream>) {
        let (stmts, outs, _) = self.lower_stmts(dag, roots);
        (quote!(#(#stmts)*), outs)
    }

    /// Statements that compute the roots and assign root k to `targets[k]` (skipped where None) as soon as its operands exist, so temporaries die early
    /// instead of all living until one final matrix literal (on the tri-rotor's full b_f, beta_f that literal kept hundreds of values live and the compiler spilled them).
    fn lower_into(&self, dag: &Dag, roots: &[Id], targets: &[Option<TokenStream>]) -> TokenStream {
        let (stmts, outs, ready) = self.lower_stmts(dag, roots);
        let mut after: Vec<Vec<TokenStream>> = vec![vec![]; stmts.len() + 1];
        for (((t, o), &r), &root) in targets.iter().zip(outs).zip(&ready).zip(roots) {
            if let Some(t) = t {
                // A constant entry is an f64 literal; a lane entry holds it in both lanes.
                let o = if self.lanes && dag.constant(root).is_some() {
                    let ft = &self.ft;
                    quote!(#ft::splat(#o))
                } else {
                    o
                };
                after[r].push(quote!(#t = #o;));
            }
        }
        let mut out = vec![];
        out.append(&mut after[0]);
        for (k, st) in stmts.into_iter().enumerate() {
            out.push(st);
            out.append(&mut after[k + 1]);
        }
        quote!(#(#out)*)
    }

    /// The statements of [`Cx::lower`], the root expressions, and for each root the number of statements after which its expression can be evaluated.
    fn lower_stmts(
        &self,
        dag: &Dag,
        roots: &[Id],
    ) -> (Vec<TokenStream>, Vec<TokenStream>, Vec<usize>) {
        let (order, uses) = dag.evaluation_order(roots);
        let mut vars: Vec<SymId> = order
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
        // f64: the sin and cos of every argument that is an input (a variable: its load is among the bindings above) in one
        // `sincos_lanes` call right after the loads; computed arguments keep their `sin_cos` where they are first needed.
        if !self.f32 {
            let lanes = self.lanes_call(dag, &order, &trig, &mut names, &mut count);
            stmts.extend(lanes);
        }
        // Statements emitted up to and including each node of `order`.
        let mut done = vec![0usize; dag.nodes.len()];
        for (oi, &id) in order.iter().enumerate() {
            if oi > 0 {
                done[order[oi - 1]] = stmts.len();
            }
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
                    stmts.push(self.sin_cos(&sn, &cn, dag, *a, &names));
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
        if let Some(&last) = order.last() {
            done[last] = stmts.len();
        }
        let outs = roots
            .iter()
            .map(|&r| self.expr_of(dag, r, &names, 0))
            .collect();
        let ready = roots.iter().map(|&r| done[r]).collect();
        (stmts, outs, ready)
    }

    /// The `sincos_lanes` statement of [`Cx::lower_stmts`] (none without such angles), naming the sin and cos nodes it computes.
    /// Angles in order of first use; an angle of which only sin or only cos is used joins too (the kernels compute both).
    fn lanes_call(
        &self,
        dag: &Dag,
        order: &[Id],
        trig: &std::collections::HashMap<Id, (Option<Id>, Option<Id>)>,
        names: &mut [Option<TokenStream>],
        count: &mut usize,
    ) -> Option<TokenStream> {
        let mut angles: Vec<Id> = vec![];
        for &id in order {
            if let Node::Call(Func::Sin | Func::Cos, a) = dag.nodes[id] {
                if matches!(dag.nodes[a], Node::Var(_)) && !angles.contains(&a) {
                    angles.push(a);
                }
            }
        }
        if angles.is_empty() {
            return None;
        }
        let (mut ss, mut cs, mut args) = (vec![], vec![], vec![]);
        for &a in &angles {
            let Node::Var(k) = dag.nodes[a] else {
                unreachable!("angles are variables")
            };
            let (sn, cn) = (format_ident!("s{}", *count), format_ident!("c{}", *count));
            *count += 1;
            let (s, c) = trig[&a];
            // An unused half of a lone sin or cos is `_`.
            ss.push(s.map_or(quote!(_), |_| quote!(#sn)));
            cs.push(c.map_or(quote!(_), |_| quote!(#cn)));
            if let Some(s) = s {
                names[s] = Some(quote!(#sn));
            }
            if let Some(c) = c {
                names[c] = Some(quote!(#cn));
            }
            let l = self.local(k);
            args.push(quote!(#l));
        }
        self.lanes_used.set(true);
        if self.lanes {
            return Some(lanes_sincos_f2(&ss, &cs, &args, &self.ft));
        }
        Some(quote!(let ([#(#ss),*], [#(#cs),*]) = sincos_lanes([#(#args),*]);))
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
            // Two lanes: the f64 output's function lane by lane (std's, or the libm crate's for no_std output).
            Node::Powf(a, b) if self.lanes => {
                let x = self.expr_of(dag, *a, names, 4);
                let y = self.expr_of(dag, *b, names, 0);
                let (ft, f) = (&self.ft, self.lane_fn("powf", "pow"));
                (quote!(#x.zip_map(#ft::from(#y), #f)), 4)
            }
            Node::Call(Func::Sqrt, a) if self.lanes => {
                let x = self.expr_of(dag, *a, names, 4);
                (quote!(#x.sqrt()), 4)
            }
            Node::Call(f, a) if self.lanes => {
                let x = self.expr_of(dag, *a, names, 4);
                let f = self.lane_fn(f.name(), libm_base(*f));
                (quote!(#x.map(#f)), 4)
            }
            Node::Powf(a, b) if self.libm => {
                let x = self.expr_of(dag, *a, names, 0);
                let y = self.expr_of(dag, *b, names, 0);
                let f = self.libm_name("pow");
                (quote!(libm::#f(#x, #y)), 4)
            }
            Node::Powf(a, b) => {
                let x = self.expr_of(dag, *a, names, 4);
                let y = self.expr_of(dag, *b, names, 0);
                (quote!(#x.powf(#y)), 4)
            }
            Node::Call(f, a) if self.libm => {
                let x = self.expr_of(dag, *a, names, 0);
                let m = self.libm_name(libm_base(*f));
                (quote!(libm::#m(#x)), 4)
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

/// [`Cx::lanes_call`] in two-lane output: one `sincos_lanes` call per lane over that lane's angles, then each sine and cosine put back
/// together as an `F2`. Not one call over both lanes: `sincos_lanes` picks its range reduction for all the angles of a call together,
/// so each lane must be grouped as the f64 function groups it to get its bits. (A helper that shares one kernel call between the lanes
/// where both take the same path executed as many instructions on the tri-rotor's campaign run, so it was dropped.)
fn lanes_sincos_f2(
    ss: &[TokenStream],
    cs: &[TokenStream],
    args: &[TokenStream],
    ft: &TokenStream,
) -> TokenStream {
    let lane_name = |name: &TokenStream, l: usize| -> TokenStream {
        if name.to_string() == "_" {
            quote!(_)
        } else {
            let id = format_ident!("{}_{}", name.to_string(), l);
            quote!(#id)
        }
    };
    let mut calls = vec![];
    for l in 0..2usize {
        let li = Literal::usize_unsuffixed(l);
        let a: Vec<TokenStream> = args.iter().map(|a| quote!(#a.lane(#li))).collect();
        let sl: Vec<TokenStream> = ss.iter().map(|n| lane_name(n, l)).collect();
        let cl: Vec<TokenStream> = cs.iter().map(|n| lane_name(n, l)).collect();
        calls.push(quote!(let ([#(#sl),*], [#(#cl),*]) = super::sincos_lanes([#(#a),*]);));
    }
    let mut join = vec![];
    for name in ss.iter().chain(cs) {
        if name.to_string() != "_" {
            let (l0, l1) = (lane_name(name, 0), lane_name(name, 1));
            join.push(quote!(let #name = #ft::new(#l0, #l1);));
        }
    }
    quote!(#(#calls)* #(#join)*)
}

/// `pub mod lanes`: the functions the two-stage kernels call, in two-lane output (every value an `F2`, lane k of run k), the lane
/// `Params`, and `Kernels2` ([`crate::emit_kernels::lane_items`]). The solves and guards stay the f64 module's, called lane by lane.
fn lane_module(
    cx: &Cx,
    d: &Derivation,
    plan: &Plan,
    lowered: &LoweredPlan,
    spec: &crate::emit_kernels::KernelSpec,
) -> TokenStream {
    let ft = quote!(::feedlin_model::F2);
    let lx = Cx {
        syms: cx.syms,
        m: cx.m,
        d: cx.d,
        ft: ft.clone(),
        na: cx.na.clone(),
        iface: cx.iface.clone(),
        libm: cx.libm,
        f32: false,
        spec_path: cx.spec_path,
        lanes_used: Default::default(),
        lanes: true,
    };
    use feedlin_model::{Function as F, System as S};
    let wanted = [F::H, F::Xdot, F::Drive, F::T(S::Actuator), F::Fa, F::Ga];
    let mut items = vec![];
    for (item, l) in &lowered.items {
        let Some(l) = l else { continue };
        items.push(match item {
            Item::Matrix(f) if wanted.contains(&f.id) => matrix_item(&lx, f, l),
            Item::BBeta(s @ (System::Plant | System::Actuator)) => b_beta_item(&lx, d, *s, l),
            Item::BBetaUDot if !spec.split => b_beta_u_dot_item(&lx, l),
            Item::ReferenceWithJacobian => reference_with_jacobian_item(&lx, l),
            Item::BBetaLeft if spec.split => {
                let nu = cx.m.inputs.len();
                let f = Fused {
                    name: "b_beta_left",
                    doc: "`super::b_beta_left` on two lanes.",
                    args: &[Arg::X, Arg::P],
                    shapes: &[(nu, 1), (nu, nu)],
                };
                fused_item(&lx, f, l)
            }
            Item::BLeftWDot if spec.split => b_left_w_dot_item(&lx, l),
            _ => continue,
        });
    }
    if lx.lanes_used.get() {
        cx.lanes_used.set(true);
    }
    // The solves the kernels call, on lanes (crate::lu::Flavour::Lanes): the plant's factor-once solve and the actuator law's where unrolled.
    let lane_solve = |pat: &[Vec<bool>], name: &str, ty: &str, what: &str| {
        crate::lu::factor_solve_tokens(
            pat,
            &format_ident!("{}", name),
            &format_ident!("{}", ty),
            what,
            &cx.iface,
            &ft,
            crate::lu::Flavour::Lanes,
        )
    };
    if spec.split {
        let (lp, _) = split_patterns(d, plan).expect("a split kernel set has both patterns");
        items.push(lane_solve(
            &lp,
            "left_factor_solve",
            "LeftLu",
            "L of the plant's beta = L K, on two lanes",
        ));
    } else {
        items.push(lane_solve(
            &beta_pattern(d, System::Plant),
            "beta_factor_solve",
            "BetaLu",
            "the plant's beta, on two lanes",
        ));
    }
    // The actuator law's solve under the f64 module's name (`spec.act_solve`): pattern-specialised, or dense (`lanes_ready`: unrolled).
    let act_pat = beta_pattern(d, System::Actuator);
    let (pat, name, what) =
        if crate::lu::has_zeros(&act_pat) && crate::lu::worth_unrolling(&act_pat) {
            (
                act_pat.clone(),
                pattern_solve_name(System::Actuator),
                "the actuators' beta, on two lanes",
            )
        } else {
            (
                crate::lu::dense(act_pat.len()),
                crate::lu::solve_name(act_pat.len()),
                "",
            )
        };
    items.push(crate::lu::solve_tokens(
        &pat,
        &name,
        what,
        &cx.iface,
        &ft,
        crate::lu::Flavour::Lanes,
    ));
    let m = cx.m;
    let pfields: Vec<Ident> = m.params.iter().map(|&k| ident(m.sym_name(k))).collect();
    let kernels = crate::emit_kernels::lane_items(spec);
    quote! {
        /// The two-stage kernels for two runs at once (`Kernels2`, `feedlin_model::TwoStageKernels2`): the functions they call on
        /// `F2` values whose lane k belongs to run k, each lane computing exactly the f64 function's bits (the same operations in the
        /// same order; sine and cosine by the module's `sincos_lanes` over both lanes, the other transcendental functions lane by lane).
        pub mod lanes {
            use super::{NA, NU, NUA, NX};
            use ::feedlin_model::F2;

            /// Two runs' parameters: lane k of each field is run k's.
            #[derive(Clone, Copy, Debug)]
            pub struct Params {
                #(pub #pfields: #ft,)*
            }

            impl Params {
                /// Lane 0 from `a`, lane 1 from `b`.
                pub fn from_pair(a: &super::Params, b: &super::Params) -> Params {
                    Params { #(#pfields: F2::new(a.#pfields, b.#pfields),)* }
                }
            }

            #(#items)*

            #kernels
        }
    }
}

/// `::feedlin_model::Arg::X` and friends.
fn arg_tokens(a: Arg) -> TokenStream {
    let v = format_ident!("{}", format!("{a:?}"));
    quote!(::feedlin_model::Arg::#v)
}

/// `::feedlin_model::Function::Law(::feedlin_model::System::Plant)` and friends.
fn function_tokens(f: Function) -> TokenStream {
    let dbg = format!("{f:?}");
    match dbg.split_once('(') {
        Some((v, s)) => {
            let (v, s) = (
                format_ident!("{}", v),
                format_ident!("{}", s.trim_end_matches(')')),
            );
            quote!(::feedlin_model::Function::#v(::feedlin_model::System::#s))
        }
        None => {
            let v = format_ident!("{}", dbg);
            quote!(::feedlin_model::Function::#v)
        }
    }
}

fn check_tokens(c: &Check) -> TokenStream {
    use feedlin_model::{Along, Wrt};
    let (t, s) = (function_tokens(c.target), function_tokens(c.source));
    let (ti, si) = (c.target_idx, c.source_idx);
    let w = format_ident!(
        "{}",
        match c.wrt {
            Wrt::X => "X",
            Wrt::Xa => "Xa",
            Wrt::XXa => "XXa",
            Wrt::U => "U",
        }
    );
    let along = match c.along {
        Along::Unit(l) => quote!(::feedlin_model::Along::Unit(#l)),
        Along::Column(f, k) => {
            let f = function_tokens(f);
            quote!(::feedlin_model::Along::Column(#f, #k))
        }
        Along::Xdot => quote!(::feedlin_model::Along::Xdot),
    };
    quote!(::feedlin_model::Check { target: #t, target_idx: #ti, source: #s, source_idx: #si, wrt: ::feedlin_model::Wrt::#w, along: #along })
}

fn used_args(dag: &Dag, roots: &[Id], syms: &[Symbol]) -> [bool; 7] {
    let mut used = [false; 7];
    for id in dag.reachable(roots) {
        if let Node::Var(k) = dag.nodes[id] {
            let a = match syms[k].kind {
                Kind::Param => Arg::P,
                Kind::State => Arg::X,
                Kind::Input => Arg::U,
                Kind::StateRate => Arg::Xdot,
                _ => Arg::Xa,
            };
            used[a as usize] = true;
        }
    }
    used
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

/// The state and parameter arguments of a system's functions, in call order.
fn system_args(s: System) -> Vec<Arg> {
    let mut a = state_args(s);
    a.push(Arg::P);
    a
}

/// Plain argument names (`x, xa, p`) for calling another generated function.
fn arg_names(args: &[Arg]) -> Vec<Ident> {
    args.iter().map(|a| format_ident!("{}", a.name())).collect()
}

/// Rows (outputs) and columns (inputs) of a system's beta.
fn beta_shape(d: &Derivation, s: System) -> (usize, usize) {
    let fl = linearisation(d, s).expect("planned systems exist");
    (fl.b.len(), fl.beta.first().map_or(0, |r| r.len()))
}

/// A matrix function's item.
fn matrix_item(cx: &Cx, f: &FnDef, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, vals) = cx.fill(dag, roots, &[(f.rows, f.cols)]);
    let ty = cx.matrix(f.rows, f.cols);
    let value = &vals[0];
    let name = format_ident!("{}", f.id.name());
    let params = cx.params(&f.args, &used);
    let shape = if f.cols == 1 {
        String::new()
    } else {
        " (row-major)".into()
    };
    let doc = docs(&format!(
        "{}\n\nShape {} x {}{shape}.{}\n\nSource: {}",
        f.doc,
        f.rows,
        f.cols,
        formula_doc(f, cx.syms),
        cx.spec_path
    ));
    quote! {
        #doc
        #[inline]
        pub fn #name(#(#params),*) -> #ty {
            #stmts
            #value
        }
    }
}

/// b and beta of one system together, sharing their subexpressions.
fn b_beta_item(cx: &Cx, d: &Derivation, s: System, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let name = format!("{}b_beta", s.prefix());
    let used = used_args(dag, roots, cx.syms);
    let (rows, cols) = beta_shape(d, s);
    let (stmts, vals) = cx.fill(dag, roots, &[(rows, 1), (rows, cols)]);
    let (bty, bval) = (cx.matrix(rows, 1), &vals[0]);
    let (betaty, betaval) = (cx.matrix(rows, cols), &vals[1]);
    let params = cx.params(&system_args(s), &used);
    let doc = docs(&format!(
        "b and beta of the {} evaluated together (shared subexpressions).\n\nSource: {}",
        describe(s),
        cx.spec_path
    ));
    let name = format_ident!("{}", name);
    quote! {
        #doc
        #[inline]
        pub fn #name(#(#params),*) -> (#bty, #betaty) {
            #stmts
            (#bval, #betaval)
        }
    }
}

/// `b_beta_left(x, p)`: b and the left factor L of beta = L K (K the rows `INPUT_ROWS` of the constant G), and `INPUT_ROWS`.
fn b_beta_left_item(cx: &Cx, d: &Derivation, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let split = d.plant_split.as_ref().expect("planned for a split beta");
    let names: Vec<&str> = split
        .rows
        .iter()
        .map(|&k| cx.syms[cx.m.states[k]].name.as_str())
        .collect();
    let doc = format!(
        "b and the left factor L of the plant's beta = L K, evaluated together: the inputs enter through a constant G, so with K = G[INPUT_ROWS, :] (parameters only) L_ik = d phi_i / d x_k over the states {} (phi_i = L_f^(r_i - 1) h_i). The two-stage kernels factor K once per parameter set and solve with L, whose structural zeros beta lacks.",
        names.join(", ")
    );
    let f = Fused {
        name: "b_beta_left",
        doc: &doc,
        args: &[Arg::X, Arg::P],
        shapes: &[(nu, 1), (nu, nu)],
    };
    let item = fused_item(cx, f, l);
    let rows: Vec<Literal> = split
        .rows
        .iter()
        .map(|&k| Literal::usize_unsuffixed(k))
        .collect();
    let rows_doc = docs(&format!("The states whose rates the inputs enter (the rows of G that are not identically zero): {}.", names.join(", ")));
    quote! {
        #rows_doc
        pub const INPUT_ROWS: [usize; NU] = [#(#rows),*];
        #item
    }
}

/// `b_left_w_dot(x, xdot, u, p)` with `u` standing for w = K u: (b + L w)' along xdot (codegen/src/chain.rs).
fn b_left_w_dot_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_left_w_dot",
        doc: "(b + L w)' along a state velocity for a fixed w, where beta = L K with the constant K = G[INPUT_ROWS, :] (`b_beta_left`): with `u` the vector w = K u this is b_dot(x, xdot) + beta_dot(x, xdot) u, what `b_beta_u_dot` gives, from a smaller forward-mode pass (neither G nor beta appears).",
        args: &[Arg::X, Arg::Xdot, Arg::U, Arg::P],
        shapes: &[(nu, 1)],
    };
    fused_item(cx, f, l)
}

/// `b_beta_u_dot(x, xdot, u, p)`: (b + beta u)' along xdot for a fixed u (codegen/src/chain.rs), the plant's b_dot + beta_dot u in one function.
fn b_beta_u_dot_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_beta_u_dot",
        doc: "(b + beta u)' along a state velocity for a fixed plant input u: b_dot(x, xdot) + beta_dot(x, xdot) u in one forward-mode pass, without forming beta_dot.\n\nWith xdot = x' this is b' + beta' u, what the two-stage law's u' = beta^-1 (v' - b' - beta' u) needs.",
        args: &[Arg::X, Arg::Xdot, Arg::U, Arg::P],
        shapes: &[(nu, 1)],
    };
    fused_item(cx, f, l)
}

/// A typed-only function returning matrices evaluated from one DAG (shared subexpressions): `shapes` (rows, cols) split the roots in order, each row-major; one shape returns the matrix, several a tuple.
struct Fused<'a> {
    name: &'a str,
    doc: &'a str,
    args: &'a [Arg],
    shapes: &'a [(usize, usize)],
}

fn fused_item(cx: &Cx, f: Fused, l: &Lowered) -> TokenStream {
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, vals) = cx.fill(dag, roots, f.shapes);
    let tys: Vec<TokenStream> = f.shapes.iter().map(|&(r, c)| cx.matrix(r, c)).collect();
    let params = cx.params(f.args, &used);
    let doc = docs(&format!("{}\n\nSource: {}", f.doc, cx.spec_path));
    let id = format_ident!("{}", f.name);
    let (ty, value) = if tys.len() == 1 {
        (tys[0].clone(), vals[0].clone())
    } else {
        (quote!((#(#tys),*)), quote!((#(#vals),*)))
    };
    quote! {
        #doc
        #[inline]
        pub fn #id(#(#params),*) -> #ty {
            #stmts
            #value
        }
    }
}

/// `b_beta_rates(x, xa, p) -> (b, beta, b', beta')` along x' = f + G d(x_a) (codegen/src/chain.rs).
fn b_beta_rates_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let nu = cx.m.inputs.len();
    let f = Fused {
        name: "b_beta_rates",
        doc: "The plant's b and beta with their time derivatives b' and beta' along the plant velocity x' = f(x) + G(x) d(x_a) that the actuator state x_a drives, in one function (shared subexpressions; b' and beta' by forward mode on the DAG of b and beta).\n\nReturns (b, beta, b', beta'): everything the two-stage law takes from the plant besides its solves (u from beta u = v - b, u' from beta u' = v' - b' - beta' u), with the state's trigonometry computed once; the same numbers as `b_beta`, `b_dot(x, &xdot(x, &drive(xa, p), p), p)` and `beta_dot(..)`.",
        args: &[Arg::X, Arg::Xa, Arg::P],
        shapes: &[(nu, 1), (nu, nu), (nu, 1), (nu, nu)],
    };
    fused_item(cx, f, l)
}

/// `reference_with_jacobian(u, p) -> (y_a,d, d y_a,d / du)` from one DAG.
fn reference_with_jacobian_item(cx: &Cx, l: &Lowered) -> TokenStream {
    let (ma, nu) = (cx.m.act_inputs.len(), cx.m.inputs.len());
    let f = Fused {
        name: "reference_with_jacobian",
        doc: "The reference map y_a,d = reference(u) and its Jacobian d reference / d u together (shared subexpressions): the same numbers as `reference` and `reference_jacobian`.",
        args: &[Arg::U, Arg::P],
        shapes: &[(ma, 1), (ma, nu)],
    };
    fused_item(cx, f, l)
}

/// The law, alpha or margin of one system (they call `b_beta`).
fn law_item(cx: &Cx, d: &Derivation, item: &Item) -> TokenStream {
    let s = match item {
        Item::Law(s) | Item::Alpha(s) | Item::Margin(s) => *s,
        _ => unreachable!("law_item takes laws"),
    };
    let args = system_args(s);
    let sig = cx.params(&args, &[true; 7]);
    let names = arg_names(&args);
    let (rows, cols) = beta_shape(d, s);
    let (vty, uty) = (cx.vector(usize_tokens(rows)), cx.vector(usize_tokens(cols)));
    let (iface, ft) = (&cx.iface, &cx.ft);
    let bb = format_ident!("{}b_beta", s.prefix());
    // Unrolled LU per law size (codegen/src/lu.rs), emitted once per size by `emit`.
    let solve = system_solve(cx, d, s);
    let name = format_ident!("{}", item.id().expect("laws are table items").name());
    let what = describe(s);
    let sing = singular_set(&linearisation(d, s).expect("planned").det, cx.syms);
    let tol = if cx.iface.is_empty() {
        "[`SINGULARITY_TOLERANCE`]".to_string()
    } else {
        "[`feedlin_model::SINGULARITY_TOLERANCE`]".to_string()
    };
    // Where det beta has state-dependent factors, the guard also checks them: the pivot ratio of a 1 x 1 or (permuted) diagonal beta is 1 however close to singular it is.
    let guarded = crate::plan::has_factor_margin(d, s);
    let fm = format_ident!("{}singular_factor_margin", s.prefix());
    let guard = if guarded {
        quote! {
            let fm = #fm(#(#names),*);
            if fm < #iface SINGULARITY_TOLERANCE {
                return Err(#iface LawError::Singular { margin: fm });
            }
        }
    } else {
        quote!()
    };
    let refuses = if guarded {
        format!("the singularity margin (the smaller of beta's LU pivot ratio after row equilibration and [`{fm}`]) is below {tol}")
    } else {
        format!("beta is numerically singular (LU pivot ratio after row equilibration below {tol})")
    };
    match item {
        Item::Law(_) => {
            let doc = docs(&format!("Feedback-linearising law of the {what}: the input u with beta u = v - b, so that y^(r) = v.\n\nReturns an error instead of NaN where {refuses}, or anything is not finite.\n\nSingular set: {sing}.\n\nSource: {}", cx.spec_path));
            quote! {
                #doc
                pub fn #name(#(#sig,)* v: &#vty) -> Result<#uty, #iface LawError> {
                    #guard
                    let (b, beta) = #bb(#(#names),*);
                    #solve(&beta, &(v - b))
                }
            }
        }
        Item::Alpha(_) => {
            let doc = docs(&format!("alpha = -beta^-1 b of the {what} (the law at v = 0; the paper writes u = alpha + beta^-1 v).\n\nReturns an error where {refuses}.\n\nSingular set: {sing}."));
            quote! {
                #doc
                pub fn #name(#(#sig),*) -> Result<#uty, #iface LawError> {
                    #guard
                    let (b, beta) = #bb(#(#names),*);
                    #solve(&beta, &(-b))
                }
            }
        }
        _ => {
            let (doc, body) = if guarded {
                (
                    format!("Scale-free distance of the {what}'s beta from singularity, in [0, 1]: the smaller of the LU pivot ratio of the row-equilibrated beta and [`{fm}`] (0 when singular). The laws refuse below {tol}.\n\nSingular set: {sing}."),
                    quote! {
                        let pivot = #iface margin(&#bb(#(#names),*).1);
                        let fm = #fm(#(#names),*);
                        if fm < pivot { fm } else { pivot }
                    },
                )
            } else {
                (
                    format!("Scale-free distance of the {what}'s beta from singularity: smallest over largest LU pivot magnitude of the row-equilibrated beta (0 when singular). The laws refuse below {tol}.\n\nSingular set: {sing}."),
                    quote!(#iface margin(&#bb(#(#names),*).1)),
                )
            };
            let doc = docs(&doc);
            quote! {
                #doc
                pub fn #name(#(#sig),*) -> #ft {
                    #body
                }
            }
        }
    }
}

/// The factor margin of one system: min over det beta's vanishing factors (positive exponent, state-dependent) of |factor| / its typical size, capped at 1.
fn factor_margin_item(cx: &Cx, d: &Derivation, s: System, l: &Lowered) -> TokenStream {
    let det = &linearisation(d, s).expect("planned").det;
    let (dag, roots) = (&l.dag, &l.roots);
    let used = used_args(dag, roots, cx.syms);
    let (stmts, outs) = cx.lower(dag, roots);
    let params = cx.params(&system_args(s), &used);
    let id = format_ident!("{}singular_factor_margin", s.prefix());
    let ft = &cx.ft;
    let list: Vec<String> = det
        .singular_factors()
        .map(|f| {
            format!(
                "`{}` (typical size {:.4e})",
                crate::pretty::pretty(&f.expr, cx.syms, 120),
                f.scale
            )
        })
        .collect();
    let checks = det.singular_factors().zip(&outs).map(|(f, o)| {
        let inv = lit(1.0 / f.scale);
        quote! {
            let a = (#o).abs() * #inv;
            // A NaN factor counts as singular.
            if a < m || a.is_nan() {
                m = a;
            }
        }
    });
    let one = lit(1.0);
    let zero = lit(0.0);
    let doc = docs(&format!(
        "Singularity guard of the {}'s laws, in [0, 1]: the smallest |f_k(x)| / s_k over the state-dependent factors f_k of det beta with positive exponent, \
         each relative to its typical size s_k (its root mean square over the generator's probe points: states within +-[0.3, 1.5] in spec units, parameters within 40 % of their defaults), capped at 1; 0 where a factor is not finite.\n\n\
         Factors: {}.\n\nA factor margin of 1e-12 means a factor is 1e-12 of its typical size: the law's input grows like its reciprocal.\n\nSource: {}",
        describe(s),
        list.join(", "),
        cx.spec_path
    ));
    quote! {
        #doc
        #[inline]
        pub fn #id(#(#params),*) -> #ft {
            #stmts
            let mut m = #one;
            #(#checks)*
            if m.is_nan() { #zero } else { m }
        }
    }
}

/// det beta of one system from its factored form.
fn det_item(cx: &Cx, d: &Derivation, s: System, l: &Lowered) -> TokenStream {
    let det = &linearisation(d, s).expect("planned").det;
    let (dag, roots) = (&l.dag, &l.roots);
    let name = Function::DetBeta(s).name();
    let used = used_args(dag, roots, cx.syms);
    let (stmts, outs) = cx.lower(dag, roots);
    let o = &outs[0];
    let id = format_ident!("{}", name);
    let params = cx.params(&system_args(s), &used);
    let what = match s {
        System::Plant => "plant",
        System::Full => "full system",
        System::Actuator => "actuator subsystem",
    };
    let doc = docs(&format!(
        "det beta of the {what}, from its factored form: {}.\n\nSingular set: {}.\n\nSource: {}",
        det_text(det, cx.syms),
        singular_set(det, cx.syms),
        cx.spec_path
    ));
    let ft = &cx.ft;
    quote! {
        #doc
        pub fn #id(#(#params),*) -> #ft {
            #stmts
            #o
        }
    }
}

/// The dispatch arm and the table entry of a table item (everything but `b_beta`).
fn table_entry(
    cx: &Cx,
    d: &Derivation,
    item: &Item,
    index: usize,
) -> Option<(TokenStream, TokenStream)> {
    let id = item.id()?;
    let name = format_ident!("{}", id.name());
    let i = Literal::usize_unsuffixed(index);
    let (args, rows, cols, doc): (Vec<Arg>, usize, usize, String) = match item {
        Item::Matrix(f) => (f.args.clone(), f.rows, f.cols, f.doc.clone()),
        Item::Law(s) => {
            let mut a = system_args(*s);
            a.push(Arg::V);
            (
                a,
                beta_shape(d, *s).1,
                1,
                "feedback-linearising law u = beta^-1 (v - b)".into(),
            )
        }
        Item::Alpha(s) => (
            system_args(*s),
            beta_shape(d, *s).1,
            1,
            "alpha = -beta^-1 b".into(),
        ),
        Item::Margin(s) => (
            system_args(*s),
            1,
            1,
            "scale-free singularity margin of beta".into(),
        ),
        Item::Det(s) => {
            let what = match s {
                System::Plant => "plant",
                System::Full => "full system",
                System::Actuator => "actuator subsystem",
            };
            (
                system_args(*s),
                1,
                1,
                format!("determinant of the {what}'s decoupling matrix"),
            )
        }
        Item::BBeta(_)
        | Item::BBetaUDot
        | Item::BBetaRates
        | Item::ReferenceWithJacobian
        | Item::BBetaLeft
        | Item::BLeftWDot
        | Item::FactorMargin(_) => return None,
    };
    let len = rows * cols;
    let arm = match item {
        Item::Law(s) => {
            let call = cx.slice_args(&system_args(*s));
            let r = Literal::usize_unsuffixed(beta_shape(d, *s).0);
            let v = arg_tokens(Arg::V);
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let u = #name(#(#call,)* &a.vector::<#r>(#v)?)?;
                out.copy_from_slice(u.as_slice());
            })
        }
        Item::Alpha(_) => {
            let call = cx.slice_args(&args);
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let u = #name(#(#call),*)?;
                out.copy_from_slice(u.as_slice());
            })
        }
        Item::Margin(_) | Item::Det(_) => {
            let call = cx.slice_args(&args);
            quote!(#i => {
                ::feedlin_model::check_out(out, 1)?;
                out[0] = #name(#(#call),*);
            })
        }
        _ => {
            let call = cx.slice_args(&args);
            let c = Literal::usize_unsuffixed(cols);
            // The typed result is column-major; the table is row-major.
            quote!(#i => {
                ::feedlin_model::check_out(out, #len)?;
                let r = #name(#(#call),*);
                for (k, o) in out.iter_mut().enumerate() {
                    *o = r[(k / #c, k % #c)];
                }
            })
        }
    };
    let (fid, fname) = (function_tokens(id), id.name());
    let argt: Vec<TokenStream> = args.iter().map(|&a| arg_tokens(a)).collect();
    let (r, c) = (
        Literal::usize_unsuffixed(rows),
        Literal::usize_unsuffixed(cols),
    );
    let info = quote!(::feedlin_model::FnInfo { id: #fid, name: #fname, doc: #doc, rows: #r, cols: #c, args: &[#(#argt),*] });
    Some((arm, info))
}

/// Names of a list of symbols, and their descriptions.
fn names_and_descs(m: &Model, list: &[SymId]) -> (Vec<String>, Vec<String>) {
    (
        list.iter().map(|&k| m.sym_name(k).to_string()).collect(),
        list.iter().map(|&k| m.syms[k].desc.clone()).collect(),
    )
}

/// Dimension consts, names, relative degrees and `Params`.
fn header_items(cx: &Cx, d: &Derivation, opts: &Options) -> TokenStream {
    let shapes = shape_consts(cx, d);
    let params = params_struct(cx, opts);
    quote!(#shapes #params)
}

/// Sizes, names, descriptions and relative degrees as constants.
fn shape_consts(cx: &Cx, d: &Derivation) -> TokenStream {
    let m = cx.m;
    let n = |v: usize| Literal::usize_unsuffixed(v);
    let (nx, nu, na, nua, np) = (
        n(m.states.len()),
        n(m.inputs.len()),
        n(m.act_states.len()),
        n(m.act_inputs.len()),
        n(m.params.len()),
    );
    let (sn, sd) = names_and_descs(m, &m.states);
    let (inn, ind) = names_and_descs(m, &m.inputs);
    let (an, ad) = names_and_descs(m, &m.act_states);
    let (ain, _) = names_and_descs(m, &m.act_inputs);
    let outn: Vec<&str> = m.outputs.iter().map(|o| o.name.as_str()).collect();
    let outd: Vec<&str> = m.outputs.iter().map(|o| o.text.as_str()).collect();
    let aoutn: Vec<String> = m
        .actuators
        .as_ref()
        .map(|a| a.outputs.iter().map(|o| o.name.clone()).collect())
        .unwrap_or_default();
    let (pn, _) = names_and_descs(m, &m.params);
    let r: Vec<Literal> = d.plant.r.iter().map(|&x| n(x)).collect();
    quote! {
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
    }
}

/// The `Params` struct with the spec's defaults and its slice conversions.
fn params_struct(cx: &Cx, opts: &Options) -> TokenStream {
    let m = cx.m;
    let ft = &cx.ft;
    let pdef: Vec<TokenStream> = m.params.iter().map(|&k| lit(m.syms[k].default)).collect();
    let pfields: Vec<Ident> = m.params.iter().map(|&k| ident(m.sym_name(k))).collect();
    let pdocs: Vec<TokenStream> = m
        .params
        .iter()
        .map(|&k| {
            docs(&format!(
                "Parameter `{}` (spec default {}; {} line {}).",
                m.sym_name(k),
                m.syms[k].default,
                cx.spec_path,
                m.syms[k].line
            ))
        })
        .collect();
    let pidx: Vec<Literal> = (0..m.params.len()).map(Literal::usize_unsuffixed).collect();
    // A model without parameters never reads the slice.
    let p_arg = if m.params.is_empty() {
        format_ident!("_p")
    } else {
        format_ident!("p")
    };
    let serde = match opts.serde.as_deref() {
        None => quote!(),
        Some("") => quote!(#[derive(serde::Serialize, serde::Deserialize)]),
        Some(feature) => {
            quote!(#[cfg_attr(feature = #feature, derive(serde::Serialize, serde::Deserialize))])
        }
    };
    quote! {
        /// Parameters of the model, defaults from the spec.
        #[derive(Clone, Copy, Debug, PartialEq)]
        #serde
        pub struct Params {
            #(#pdocs pub #pfields: #ft,)*
        }
        impl Default for Params {
            fn default() -> Self {
                Params { #(#pfields: #pdef,)* }
            }
        }
        impl Params {
            /// Parameters from a slice in spec order (at least `NP` entries).
            pub fn from_slice(#p_arg: &[#ft]) -> Self {
                Params { #(#pfields: p[#pidx],)* }
            }
            /// Parameters as an array in spec order.
            pub fn to_array(&self) -> [#ft; NP] {
                [#(self.#pfields),*]
            }
        }
    }
}

/// The error type, tolerance and guarded solve inside the file, for standalone and f32 output; the same code as feedlin-model's, in the chosen float type.
fn support_items(cx: &Cx) -> TokenStream {
    let src = include_str!("../../model/src/solve.rs");
    let body: String = src
        .lines()
        .filter(|l| !l.starts_with("//!") && !l.starts_with("use "))
        .collect::<Vec<_>>()
        .join("\n");
    let body = if cx.f32 {
        // Scale the tolerance with the float type's precision: the same multiple of the machine epsilon as f64's 1e-12.
        let tol = (1e-12 / f64::EPSILON * f64::from(f32::EPSILON)) as f32;
        body.replace("f64", "f32").replace(
            "pub const SINGULARITY_TOLERANCE: f32 = 1e-12;",
            &format!("pub const SINGULARITY_TOLERANCE: f32 = {tol:e};"),
        )
    } else {
        body
    };
    let body = body
        .replace("SMatrix<", &format!("{}::SMatrix<", cx.na))
        .replace("SVector<", &format!("{}::SVector<", cx.na))
        .replace("SVector::<", &format!("{}::SVector::<", cx.na));
    let code: TokenStream = body
        .parse()
        .expect("feedlin-model's solve.rs is valid Rust");
    let ft = &cx.ft;
    quote! {
        /// Why a law could not be evaluated.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub enum LawError {
            /// The decoupling matrix is numerically singular here; `margin` is its pivot ratio.
            Singular { margin: #ft },
            /// Some entry of b or beta is not finite (the state is on the singular set of the expressions themselves).
            NonFinite,
        }
        impl core::fmt::Display for LawError {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                match self {
                    LawError::Singular { margin } => write!(f, "decoupling matrix is singular here (singularity margin {margin:e} < {SINGULARITY_TOLERANCE:e})"),
                    LawError::NonFinite => write!(f, "b or beta is not finite here"),
                }
            }
        }
        impl core::error::Error for LawError {}
        #code
    }
}

/// `[actuators.limits]` as `feedlin_model::Limit` entries, for the runtime's input saturation and state stops.
fn limit_tokens(m: &Model, rates: bool) -> Vec<TokenStream> {
    m.actuators
        .iter()
        .flat_map(|a| if rates { &a.rate_limits } else { &a.limits })
        .map(|l| {
            let on = if l.input {
                quote!(::feedlin_model::LimitOn::Input)
            } else {
                quote!(::feedlin_model::LimitOn::State)
            };
            let (index, min, max) = (Literal::usize_unsuffixed(l.index), lit(l.min), lit(l.max));
            quote!(::feedlin_model::Limit { on: #on, index: #index, min: #min, max: #max })
        })
        .collect()
}

/// The spec's `[scenario]` as a `feedlin_model::Scenario` (or `None`).
fn scenario_tokens(m: &Model) -> TokenStream {
    match &m.scenario {
        None => quote!(None),
        Some(sc) => {
            let pairs = |v: &[(usize, f64)]| -> Vec<TokenStream> {
                v.iter()
                    .map(|&(i, x)| {
                        let (i, x) = (Literal::usize_unsuffixed(i), lit(x));
                        quote!((#i, #x))
                    })
                    .collect()
            };
            let (ini, rf, tr, wc) = (
                pairs(&sc.initial),
                pairs(&sc.reference),
                pairs(&sc.trim),
                pairs(&sc.crossover),
            );
            let t_end = match sc.t_end {
                Some(t) => {
                    let t = lit(t);
                    quote!(Some(#t))
                }
                None => quote!(None),
            };
            quote!(Some(::feedlin_model::Scenario { initial: &[#(#ini),*], reference: &[#(#rf),*], trim: &[#(#tr),*], crossover: &[#(#wc),*], t_end: #t_end }))
        }
    }
}

/// The spec's `[uncertainty]` as `feedlin_model::Dispersion` values.
fn dispersion_tokens(m: &Model) -> Vec<TokenStream> {
    m.uncertainty
        .iter()
        .map(|d| {
            let on = if d.initial { quote!(Initial) } else { quote!(Param) };
            let (i, a, b, known) = (Literal::usize_unsuffixed(d.index), lit(d.a), lit(d.b), d.known);
            let dist = if d.normal {
                quote!(Normal { mean: #a, sd: #b })
            } else {
                quote!(Uniform { lo: #a, hi: #b })
            };
            quote!(::feedlin_model::Dispersion { on: ::feedlin_model::DispersionOn::#on, index: #i, distribution: ::feedlin_model::Distribution::#dist, known: #known })
        })
        .collect()
}

/// The `Model` implementation: the function table, the check relations and the slice-level dispatch.
fn model_impl(
    cx: &Cx,
    d: &Derivation,
    plan: &Plan,
    doc: &str,
    spec_hash: &str,
    (kernels, lanes): (bool, bool),
) -> TokenStream {
    let m = cx.m;
    let one = if kernels {
        crate::emit_kernels::model_method()
    } else {
        quote!()
    };
    let two = if lanes {
        crate::emit_kernels::lane_model_method()
    } else {
        quote!()
    };
    let kernels_method = quote!(#one #two);
    let (mut arms, mut infos) = (vec![], vec![]);
    for item in &plan.items {
        if let Some((arm, info)) = table_entry(cx, d, item, infos.len()) {
            arms.push(arm);
            infos.push(info);
        }
    }
    let checks: Vec<TokenStream> = plan.checks.iter().map(check_tokens).collect();
    let n = |v: usize| Literal::usize_unsuffixed(v);
    let degrees = |s: System| -> Vec<Literal> {
        linearisation(d, s)
            .map(|fl| fl.r.iter().map(|&x| n(x)).collect())
            .unwrap_or_default()
    };
    let (rf, ra) = (degrees(System::Full), degrees(System::Actuator));
    let has_act = d.act.is_some();
    let has_c = d.act.as_ref().is_some_and(|a| a.c1c2.is_some());
    let has_ref = d.act.as_ref().is_some_and(|a| a.reference.is_some());
    let text = |s: System, f: fn(&crate::derive::Det, &[Symbol]) -> String| {
        linearisation(d, s)
            .map(|fl| f(&fl.det, cx.syms))
            .unwrap_or_default()
    };
    let (plant_det, plant_sing) = (
        text(System::Plant, det_text),
        text(System::Plant, singular_set),
    );
    let (full_det, full_sing) = (
        text(System::Full, det_text),
        text(System::Full, singular_set),
    );
    let (plant_undef, full_undef) = (
        text(System::Plant, crate::plan::undefined_where),
        text(System::Full, crate::plan::undefined_where),
    );
    let zd = n(d.plant.zero_dynamics_dim());
    let zdf = n(d.act.as_ref().map_or(0, |a| a.full.zero_dynamics_dim()));
    let pdef: Vec<TokenStream> = m.params.iter().map(|&k| lit(m.syms[k].default)).collect();
    let (name, spec_path) = (&m.name, cx.spec_path);
    let (limits, rate_limits) = (limit_tokens(m, false), limit_tokens(m, true));
    let scenario = scenario_tokens(m);
    let uncertainty = dispersion_tokens(m);
    let estimation_method = crate::measurements::model_method(m);
    quote! {
        /// This model in the registry.
        pub struct ThisModel;
        /// The registry entry.
        pub static MODEL: ThisModel = ThisModel;
        static INFO: ::feedlin_model::ModelInfo = ::feedlin_model::ModelInfo {
            name: #name,
            doc: #doc,
            spec_path: #spec_path,
            spec_hash: #spec_hash,
            state_names: &STATE_NAMES,
            state_descriptions: &STATE_DESCRIPTIONS,
            input_names: &INPUT_NAMES,
            input_descriptions: &INPUT_DESCRIPTIONS,
            output_names: &OUTPUT_NAMES,
            actuator_state_names: &ACTUATOR_STATE_NAMES,
            actuator_state_descriptions: &ACTUATOR_STATE_DESCRIPTIONS,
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
            undefined_where: #plant_undef,
            full_undefined_where: #full_undef,
            report_text: REPORT_TEXT,
            report_json: REPORT_JSON,
            functions: &[#(#infos),*],
            checks: &[#(#checks),*],
            actuator_limits: &[#(#limits),*],
            actuator_rate_limits: &[#(#rate_limits),*],
            scenario: #scenario,
            uncertainty: &[#(#uncertainty),*],
        };
        /// Parameters from a slice, refusing a wrong length.
        fn params_from(p: &[f64]) -> Result<Params, ::feedlin_model::LawError> {
            if p.len() != NP {
                return Err(::feedlin_model::LawError::WrongLength { arg: ::feedlin_model::Arg::P, expected: NP, got: p.len() });
            }
            Ok(Params::from_slice(p))
        }
        impl ::feedlin_model::Model for ThisModel {
            fn info(&self) -> &'static ::feedlin_model::ModelInfo {
                &INFO
            }
            fn call(&self, which: usize, a: &::feedlin_model::Args<'_>, out: &mut [f64]) -> Result<(), ::feedlin_model::LawError> {
                match which {
                    #(#arms)*
                    _ => return Err(::feedlin_model::LawError::UnknownFunction(which)),
                }
                Ok(())
            }
            #kernels_method
            #estimation_method
        }
    }
}

/// Module documentation: what the model is, its dimensions, degrees, determinants and singular sets.
pub(crate) fn module_doc(
    m: &Model,
    d: &Derivation,
    zd: &ZeroDynamics,
    syms: &[Symbol],
    spec_path: &str,
) -> String {
    let list = |ns: &[String], ds: &[String]| {
        ns.iter()
            .zip(ds)
            .map(|(a, b)| format!("`{a}` {b}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (sn, sd) = names_and_descs(m, &m.states);
    let (inn, ind) = names_and_descs(m, &m.inputs);
    let (an, ad) = names_and_descs(m, &m.act_states);
    let (ain, aind) = names_and_descs(m, &m.act_inputs);
    let outs = m
        .outputs
        .iter()
        .map(|o| format!("`{} = {}`", o.name, o.text))
        .collect::<Vec<_>>()
        .join(", ");
    let params = m
        .params
        .iter()
        .map(|&k| format!("`{}` = {}", m.sym_name(k), m.syms[k].default))
        .collect::<Vec<_>>()
        .join(", ");
    let actuators = match &d.act {
        Some(a) => format!(
            "\n- actuator states: {}\n- actuator inputs: {}\n- full-system relative degrees {:?}; det beta_f = {}\n- singular set of the classical (full-system) law: {}",
            list(&an, &ad),
            list(&ain, &aind),
            a.full.r,
            det_text(&a.full.det, syms),
            singular_set(&a.full.det, syms)
        ),
        None => String::new(),
    };
    format!(
        "Model `{}` generated from `{spec_path}`.\n\n{}\n\n- states ({}): {}\n- inputs ({}): {}\n- outputs: {outs}\n- parameters: {params}\n- relative degrees {:?}, zero dynamics of dimension {}: {}\n- det beta = {}\n- singular set of the plant law: {}{}{actuators}",
        m.name,
        m.doc,
        m.states.len(),
        list(&sn, &sd),
        m.inputs.len(),
        list(&inn, &ind),
        d.plant.r,
        d.plant.zero_dynamics_dim(),
        zd.verdict(),
        det_text(&d.plant.det, syms),
        singular_set(&d.plant.det, syms),
        match crate::plan::undefined_where(&d.plant.det, syms) {
            u if u.is_empty() => String::new(),
            u => format!("\n- undefined where {u} (a factor of det beta's denominator)"),
        },
    )
}

/// Emits one model module from its plan.
pub fn emit(
    m: &Model,
    d: &Derivation,
    plan: &Plan,
    lowered: &LoweredPlan,
    zero_dynamics: &Analysis,
    spec_path: &str,
    spec_hash: &str,
    opts: &Options,
) -> Emitted {
    let self_contained = opts.self_contained();
    let cx = Cx {
        syms: &d.syms,
        m,
        d,
        ft: if opts.float == Float::F32 {
            quote!(f32)
        } else {
            quote!(f64)
        },
        na: quote!(nalgebra),
        iface: if self_contained {
            quote!()
        } else {
            quote!(::feedlin_model::)
        },
        libm: opts.no_std,
        f32: opts.float == Float::F32,
        spec_path,
        lanes_used: Default::default(),
        lanes: false,
    };
    // Through feedlin-model's re-export, so a user crate needs no nalgebra dependency of its own (and cannot get a mismatched one).
    let mut items = if self_contained {
        vec![]
    } else {
        vec![quote!(
            use ::feedlin_model::nalgebra;
        )]
    };
    items.push(header_items(&cx, d, opts));
    if self_contained {
        items.push(support_items(&cx));
    }
    for (item, l) in &lowered.items {
        items.push(match (item, l) {
            (Item::Matrix(f), Some(l)) => matrix_item(&cx, f, l),
            (Item::BBeta(s), Some(l)) => b_beta_item(&cx, d, *s, l),
            (Item::BBetaUDot, Some(l)) => b_beta_u_dot_item(&cx, l),
            (Item::BBetaRates, Some(l)) => b_beta_rates_item(&cx, l),
            (Item::ReferenceWithJacobian, Some(l)) => reference_with_jacobian_item(&cx, l),
            (Item::BBetaLeft, Some(l)) => b_beta_left_item(&cx, d, l),
            (Item::BLeftWDot, Some(l)) => b_left_w_dot_item(&cx, l),
            (Item::Det(s), Some(l)) => det_item(&cx, d, *s, l),
            (Item::FactorMargin(s), Some(l)) => factor_margin_item(&cx, d, *s, l),
            (law, _) => law_item(&cx, d, law),
        });
    }
    items.extend(solve_items(&cx, d, plan));
    let kernels = if self_contained {
        None
    } else {
        kernel_spec(&cx, d, plan)
    };
    // Two-lane kernels where every solve they call unrolls (the actuator law's too: beyond MAX_UNROLLED inputs it is the interface's
    // generic solve, which has no lane version); without them a campaign runs one run at a time.
    let lanes = kernels.as_ref().filter(|_| {
        let pat = beta_pattern(d, System::Actuator);
        (crate::lu::has_zeros(&pat) && crate::lu::worth_unrolling(&pat))
            || pat.len() <= crate::lu::MAX_UNROLLED
    });
    if let Some(k) = &kernels {
        items.push(crate::emit_kernels::items(k));
    }
    if let Some(k) = lanes {
        items.push(lane_module(&cx, d, plan, lowered, k));
    }
    items.push(zero_dynamics_items(&cx, &zero_dynamics.plant));
    // After every lowered function (the zero dynamics' too): one private helper per module that uses it.
    if cx.lanes_used.get() {
        items.push(crate::lanes::helper_tokens(cx.libm));
    }
    let module_doc = module_doc(m, d, &zero_dynamics.plant, &d.syms, spec_path);
    let has_model = !self_contained;
    if has_model {
        items.push(model_impl(
            &cx,
            d,
            plan,
            &module_doc,
            spec_hash,
            (kernels.is_some(), lanes.is_some()),
        ));
    }
    let own_module = opts.own_module();
    let inner = if own_module {
        own_module_attributes(&module_doc)
    } else {
        quote!()
    };
    Emitted {
        tokens: quote!(#inner #(#items)*),
        module_doc,
        has_model,
        own_module,
    }
}

/// The plant's zero-dynamics vector field in its complementary coordinates (models with zero dynamics whose coordinates were found).
fn zero_dynamics_items(cx: &Cx, zd: &ZeroDynamics) -> TokenStream {
    if zd.dimension == 0 || zd.coordinates.is_empty() {
        return quote!();
    }
    let m = cx.m;
    let idx: Vec<Literal> = zd
        .coordinates
        .iter()
        .filter_map(|c| m.states.iter().position(|&k| m.sym_name(k) == c))
        .map(Literal::usize_unsuffixed)
        .collect();
    let k = Literal::usize_unsuffixed(idx.len());
    let names = &zd.coordinates;
    let (vx, vk) = (cx.vector(quote!(NX)), cx.vector(quote!(#k)));
    let iface = &cx.iface;
    let coords_doc = docs(&format!(
        "The states completing the normal-form coordinates T(x) to a local diffeomorphism at the zero dynamics' equilibrium: eta = ({}).",
        names.join(", ")
    ));
    let doc = docs(&format!(
        "Zero dynamics of the plant: eta' for eta = ({}), under the law at v = 0 (u = alpha(x), so y^(r) = 0), i.e. the selected rows of f(x) + G(x) alpha(x). \
         On the manifold T(x) = T_ref (outputs held at a constant reference) this is eta' = q(T_ref, eta), the internal dynamics the law leaves free.\n\n\
         At the reference {}: {}.\n\nReturns an error where alpha does (the singular set).\n\nSource: {}",
        names.join(", "),
        zd.reference.iter().map(|(n, v)| format!("{n} = {v}")).collect::<Vec<_>>().join(", "),
        zd.verdict(),
        cx.spec_path
    ));
    quote! {
        #coords_doc
        pub const ZERO_DYNAMICS_COORDINATES: [&str; #k] = [#(#names),*];
        #doc
        pub fn zero_dynamics(x: &#vx, p: &Params) -> Result<#vk, #iface LawError> {
            let u = alpha(x, p)?;
            let xd = xdot(x, &u, p);
            Ok(<#vk>::from([#(xd[#idx]),*]))
        }
    }
}

/// The model's report (text and JSON) as constants, so the runtime's `report MODEL` needs no generator.
pub fn report_items(r: &crate::report::Report) -> TokenStream {
    let text = r.text();
    let json = serde_json::to_string_pretty(&r.json()).unwrap_or_default();
    quote! {
        /// What `feedlin-codegen report` prints for this spec (relative degrees, zero dynamics, factored determinants, singular sets, operation counts).
        pub const REPORT_TEXT: &str = #text;
        /// The same report as JSON (`feedlin-codegen report --json`).
        pub const REPORT_JSON: &str = #json;
    }
}

/// The unrolled solves (codegen/src/lu.rs): a dense `lu_solveN` per law size and a pattern-specialised `PREFIXbeta_solve` for a system whose beta has structural zeros.
/// Models with the two-stage fused functions also get `beta_factor_solve` and its `BetaLu` (one factorisation of the plant's beta for the law's u and u').
fn solve_items(cx: &Cx, d: &Derivation, plan: &Plan) -> Vec<TokenStream> {
    let unrolled = |s: &&System| crate::lu::worth_unrolling(&beta_pattern(d, **s));
    let sizes: std::collections::BTreeSet<usize> = plan
        .systems
        .iter()
        .filter(unrolled)
        .filter(|&&s| !crate::lu::has_zeros(&beta_pattern(d, s)))
        .map(|&s| beta_shape(d, s).0)
        .collect();
    let mut items: Vec<TokenStream> = sizes
        .into_iter()
        .map(|n| {
            crate::lu::solve_tokens(
                &crate::lu::dense(n),
                &crate::lu::solve_name(n),
                "",
                &cx.iface,
                &cx.ft,
                crate::lu::Flavour::Scalar,
            )
        })
        .collect();
    for &s in plan.systems.iter().filter(unrolled) {
        let pat = beta_pattern(d, s);
        let what = format!("the {}'s beta", describe(s));
        if crate::lu::has_zeros(&pat) {
            items.push(crate::lu::solve_tokens(
                &pat,
                &pattern_solve_name(s),
                &what,
                &cx.iface,
                &cx.ft,
                crate::lu::Flavour::Scalar,
            ));
        }
    }
    // The two-stage law's factor-once solve, beside its other fused functions.
    let two_stage = plan.items.iter().any(|i| matches!(i, Item::BBetaRates));
    let plant_pat = beta_pattern(d, System::Plant);
    if two_stage && crate::lu::worth_unrolling(&plant_pat) {
        items.push(crate::lu::factor_solve_tokens(
            &plant_pat,
            &format_ident!("beta_factor_solve"),
            &format_ident!("BetaLu"),
            &format!("the {}'s beta", describe(System::Plant)),
            &cx.iface,
            &cx.ft,
            crate::lu::Flavour::Scalar,
        ));
    }
    // The split beta = L K's two factorisations, for the two-stage kernels.
    if let Some((lp, kp)) = split_patterns(d, plan) {
        items.push(crate::lu::factor_solve_tokens(
            &lp,
            &format_ident!("left_factor_solve"),
            &format_ident!("LeftLu"),
            "the left factor L of the plant's beta = L K (`b_beta_left`)",
            &cx.iface,
            &cx.ft,
            crate::lu::Flavour::Scalar,
        ));
        items.push(crate::lu::factor_solve_tokens(
            &kp,
            &format_ident!("input_factor_solve"),
            &format_ident!("InputLu"),
            "the constant factor K = G[INPUT_ROWS, :] of the plant's beta = L K",
            &cx.iface,
            &cx.ft,
            crate::lu::Flavour::Scalar,
        ));
    }
    items
}

/// A matrix's structural pattern: true where an entry may be nonzero.
type Pattern = Vec<Vec<bool>>;

/// The structural patterns of L and K where the plan has the split beta = L K and both solves unroll.
fn split_patterns(d: &Derivation, plan: &Plan) -> Option<(Pattern, Pattern)> {
    if !plan.items.iter().any(|i| matches!(i, Item::BBetaLeft)) {
        return None;
    }
    let split = d.plant_split.as_ref()?;
    let lp: Pattern = split
        .l
        .iter()
        .map(|r| r.iter().map(|t| !t.expr.is_zero_literal()).collect())
        .collect();
    let kp: Pattern = split
        .rows
        .iter()
        .map(|&k| {
            d.g.iter()
                .map(|col| !col[k].expr.is_zero_literal())
                .collect()
        })
        .collect();
    (crate::lu::worth_unrolling(&lp) && crate::lu::worth_unrolling(&kp)).then_some((lp, kp))
}

/// The two-stage kernels' calls (codegen/src/emit_kernels.rs), for a model whose module has everything they use: the actuator subsystem's law,
/// the reference map with its Jacobian, and `beta_factor_solve` (the plant solve unrolled); f64 only, as the interface's slices are.
fn kernel_spec(cx: &Cx, d: &Derivation, plan: &Plan) -> Option<crate::emit_kernels::KernelSpec> {
    let ready = !cx.f32
        && plan.items.iter().any(|i| matches!(i, Item::BBetaRates))
        && plan
            .items
            .iter()
            .any(|i| matches!(i, Item::ReferenceWithJacobian))
        && plan.systems.contains(&System::Actuator)
        && crate::lu::worth_unrolling(&beta_pattern(d, System::Plant));
    let guard = |s: System| {
        crate::plan::has_factor_margin(d, s)
            .then(|| format_ident!("{}singular_factor_margin", s.prefix()))
    };
    ready.then(|| crate::emit_kernels::KernelSpec {
        plant_guard: guard(System::Plant),
        act_guard: guard(System::Actuator),
        act_solve: system_solve(cx, d, System::Actuator),
        split: split_patterns(d, plan).is_some(),
    })
}

/// Structural pattern of a system's beta: false where the symbolic entry is the literal 0.
fn beta_pattern(d: &Derivation, s: System) -> Vec<Vec<bool>> {
    let fl = linearisation(d, s).expect("planned systems exist");
    fl.beta
        .iter()
        .map(|r| r.iter().map(|t| !t.expr.is_zero_literal()).collect())
        .collect()
}

/// `beta_solve`, `full_beta_solve`, `act_beta_solve`: the solve specialised for a system's beta pattern.
fn pattern_solve_name(s: System) -> Ident {
    format_ident!("{}beta_solve", s.prefix())
}

/// The solve a system's law calls: pattern-specialised, dense unrolled or generic.
fn system_solve(cx: &Cx, d: &Derivation, s: System) -> TokenStream {
    let n = beta_shape(d, s).0;
    let pat = beta_pattern(d, s);
    if crate::lu::has_zeros(&pat) && crate::lu::worth_unrolling(&pat) {
        let f = pattern_solve_name(s);
        quote!(#f)
    } else {
        crate::lu::solve_path(n, &cx.iface)
    }
}

fn usize_tokens(v: usize) -> TokenStream {
    let l = Literal::usize_unsuffixed(v);
    quote!(#l)
}
