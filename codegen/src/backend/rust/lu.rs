//! Token generator for fully unrolled N x N linear solves: row equilibration, LU with partial pivoting and the singularity margin, in straight-line code on locals.
//!
//! Semantics are those of the generic `solve` of feedlin-model (same error cases, same pivot choice, same margin); the differences are speed:
//! no loops or index arithmetic, one reciprocal per pivot instead of a division per multiplier, and the right-hand side eliminated together with the matrix, so no permutation is kept.
//!
//! Two refinements for a matrix whose structure is known at generation time (a system's beta, where a symbolic entry is the literal 0):
//! - **Structural zeros are skipped.** The elimination tracks which working entries can be nonzero (a swap of two rows makes both the union of their patterns,
//!   an update `a_ij -= l_ik a_kj` makes `a_ij` nonzero); a row whose entry in the pivot column is structurally zero is no pivot candidate
//!   (it could only win a tie at |0|, and then the column is zero and the solve is refused as singular either way, with margin 0), an update by a structural zero is not emitted,
//!   and a structurally zero diagonal entry with one candidate below is swapped unconditionally. A diagonal beta (first-order actuators) becomes n divisions.
//!
//! For the two-stage law, which solves twice with one beta (u, then u' whose right-hand side needs u), [`factor_solve_tokens`] emits the fused solve that
//! also returns its factors (row scales, swap decisions, multipliers, upper factor, pivot reciprocals) in a struct whose `solve` replays exactly the
//! right-hand-side operations of the fused solve, so both give the same bits. Third round, tri-rotor step: 318-320 ns against 352-358 ns with two fused
//! solves (a standalone harness, three runs; the second round's version of this split, 433 against 423 ns, kept the factors in larger arrays built
//! up in memory, and its `solve` was slower than the fused one's right-hand-side work).
//!
//! [`Flavour::Lanes`] emits the same solves on two lanes (`feedlin_model::F2`): each pivot test becomes a compare mask and a select, so
//! each lane makes the f64 solve's decisions and gets its bits, and a refusal in either lane refuses the pair.

use crate::lower::solve::{has_zeros, schedule, Step, MAX_UNROLLED};
use proc_macro2::{Ident, TokenStream};
use quote::{format_ident, quote};

fn a(i: usize, j: usize) -> Ident {
    format_ident!("a{}_{}", i, j)
}

/// The solve function a law of size `n` calls: an unrolled one (whose tokens [`solve_tokens`] makes) up to [`MAX_UNROLLED`], the interface's generic one beyond.
pub(crate) fn solve_path(n: usize, iface: &TokenStream) -> TokenStream {
    if n <= MAX_UNROLLED {
        let f = solve_name(n);
        quote!(#f)
    } else {
        quote!(#iface solve)
    }
}

/// Name of the unrolled solve for size `n`.
pub(crate) fn solve_name(n: usize) -> Ident {
    format_ident!("lu_solve{}", n)
}

/// How the solve's values are typed: f64 (or f32) scalars, or two lanes (`feedlin_model::F2`, lane k of run k) where every comparison is
/// per lane and becomes a select, so that each lane takes the scalar solve's decisions and gets its bits; a refusal then refuses both lanes.
#[derive(Clone, Copy, PartialEq)]
pub(crate) enum Flavour {
    Scalar,
    Lanes,
}

impl Flavour {
    /// `if cond { a } else { b }` (per lane).
    fn sel(self, cond: TokenStream, a: TokenStream, b: TokenStream) -> TokenStream {
        match self {
            Flavour::Scalar => quote!(if #cond { #a } else { #b }),
            Flavour::Lanes => quote!(::feedlin_model::F2::select(#cond, #a, #b)),
        }
    }
    /// `a OP b` for OP one of `>`, `<`, `>=` (per lane: a mask).
    fn cmp(self, a: TokenStream, op: &str, b: TokenStream) -> TokenStream {
        match (self, op) {
            (Flavour::Scalar, ">") => quote!(#a > #b),
            (Flavour::Scalar, "<") => quote!(#a < #b),
            (Flavour::Scalar, _) => quote!(#a >= #b),
            (Flavour::Lanes, ">") => quote!(#a.gt(#b)),
            (Flavour::Lanes, "<") => quote!(#a.lt(#b)),
            (Flavour::Lanes, _) => quote!(#a.ge(#b)),
        }
    }
    /// The constant `v` as a value.
    fn konst(self, v: f64) -> TokenStream {
        let l = proc_macro2::Literal::f64_unsuffixed(v);
        match self {
            Flavour::Scalar => quote!(#l),
            Flavour::Lanes => quote!(::feedlin_model::F2::splat(#l)),
        }
    }
    /// Entry (i, j) of the matrix argument `a`.
    fn entry(self, i: usize, j: usize) -> TokenStream {
        let (il, jl) = (lit(i), lit(j));
        match self {
            Flavour::Scalar => quote!(a[(#il, #jl)]),
            Flavour::Lanes => quote!(a[#il][#jl]),
        }
    }
    /// The types of the matrix and vector arguments and of the solution.
    fn types(self, ft: &TokenStream, nn: &proc_macro2::Literal) -> (TokenStream, TokenStream) {
        match self {
            Flavour::Scalar => (
                quote!(nalgebra::SMatrix<#ft, #nn, #nn>),
                quote!(nalgebra::SVector<#ft, #nn>),
            ),
            Flavour::Lanes => (quote!([[#ft; #nn]; #nn]), quote!([#ft; #nn])),
        }
    }
    /// The solution vector from its entries.
    fn vector(self, ft: &TokenStream, nn: &proc_macro2::Literal, outs: &[Ident]) -> TokenStream {
        match self {
            Flavour::Scalar => quote!(nalgebra::SVector::<#ft, #nn>::from([#(#outs),*])),
            Flavour::Lanes => quote!([#(#outs),*]),
        }
    }
    /// The type of a swap decision.
    fn decision(self) -> TokenStream {
        match self {
            Flavour::Scalar => quote!(bool),
            Flavour::Lanes => quote!(::feedlin_model::Mask2),
        }
    }
}

/// Statements that load the entries `a[(i, j)]` the pattern allows into `aI_J` (the others are `0.0` and never read) and the finiteness flags of what was loaded.
fn load_matrix(
    pat: &[Vec<bool>],
    touched: &[Vec<bool>],
    body: &mut Vec<TokenStream>,
    finite: &mut Vec<TokenStream>,
    rhs: bool,
    fl: Flavour,
) {
    let n = pat.len();
    for (i, row) in pat.iter().enumerate() {
        for (j, &nz) in row.iter().enumerate() {
            let v = a(i, j);
            if nz {
                let e = fl.entry(i, j);
                body.push(quote!(let mut #v = #e;));
                finite.push(quote!(#v.is_finite()));
            } else if touched[i][j] {
                // A structural zero that fill-in or a swap will write.
                let z = fl.konst(0.0);
                body.push(quote!(let mut #v = #z;));
            }
        }
        if rhs {
            let r = a(i, n);
            let il = lit(i);
            body.push(quote!(let mut #r = rhs[#il];));
            finite.push(quote!(#r.is_finite()));
        }
    }
}

/// Row equilibration of the loaded entries (and the right-hand side column when `rhs`): each row scaled by the reciprocal of its largest magnitude, kept in `sI`.
fn equilibrate(pat: &[Vec<bool>], body: &mut Vec<TokenStream>, rhs: bool, fl: Flavour) {
    let n = pat.len();
    for (i, row) in pat.iter().enumerate() {
        let cols: Vec<Ident> = (0..n).filter(|&j| row[j]).map(|j| a(i, j)).collect();
        let s = format_ident!("s{}", i);
        let Some((first, rest)) = cols.split_first() else {
            let one = fl.konst(1.0);
            body.push(quote!(let #s = #one;));
            continue;
        };
        let mut scaled = cols.clone();
        if rhs {
            scaled.push(a(i, n));
        }
        // Plain comparisons rather than f64::max: the inputs are finite here, and max's NaN handling costs several instructions per step of this chain.
        let mut amax = quote!(#first.abs());
        for c in rest {
            let pick = fl.sel(fl.cmp(quote!(c), ">", quote!(m)), quote!(c), quote!(m));
            amax = quote!({ let m = #amax; let c = #c.abs(); #pick });
        }
        let (zero, one) = (fl.konst(0.0), fl.konst(1.0));
        let scale = fl.sel(fl.cmp(quote!(#s), ">", zero), quote!(1.0 / #s), one);
        body.push(quote! {
            let #s = #amax;
            let #s = #scale;
            #(#scaled *= #s;)*
        });
    }
}

/// The elimination statements; the right-hand side column `aI_N` is swapped and eliminated with the matrix when `rhs`.
/// With `keep_swaps`, the decision of the c-th conditional swap is also kept in `swC` (for [`factor_solve_tokens`]).
fn eliminate(
    n: usize,
    ft: &TokenStream,
    steps: &[Step],
    body: &mut Vec<TokenStream>,
    rhs: bool,
    keep_swaps: bool,
    fl: Flavour,
) {
    let mut kept = 0usize;
    let zero = fl.konst(0.0);
    let inf = match fl {
        Flavour::Scalar => quote!(#ft::INFINITY),
        Flavour::Lanes => quote!(::feedlin_model::F2::splat(f64::INFINITY)),
    };
    body.push(quote! {
        let mut pmin = #inf;
        let mut pmax: #ft = #zero;
    });
    for st in steps {
        match st {
            Step::Swap { k, i, cond, cols } => {
                let (k, i) = (*k, *i);
                let mut cols = cols.clone();
                if rhs {
                    cols.push(n);
                }
                swap_rows(
                    k,
                    i,
                    *cond,
                    &cols,
                    body,
                    keep_swaps.then_some(&mut kept),
                    fl,
                );
            }
            Step::Pivot(k) => {
                let d = a(*k, *k);
                let inv = format_ident!("inv{}", k);
                let lo = fl.sel(
                    fl.cmp(quote!(d), "<", quote!(pmin)),
                    quote!(d),
                    quote!(pmin),
                );
                let hi = fl.sel(
                    fl.cmp(quote!(d), ">", quote!(pmax)),
                    quote!(d),
                    quote!(pmax),
                );
                body.push(quote! {
                    let d = #d.abs();
                    pmin = #lo;
                    pmax = #hi;
                    let #inv = 1.0 / #d;
                });
            }
            Step::Elim { i, k, cols } => {
                let l = format_ident!("l{}_{}", i, k);
                let (aik, inv) = (a(*i, *k), format_ident!("inv{}", k));
                let mut cs = cols.clone();
                if rhs {
                    cs.push(n);
                }
                let upd: Vec<TokenStream> = cs
                    .iter()
                    .map(|&j| {
                        let (x, y) = (a(*i, j), a(*k, j));
                        quote!(#x -= #l * #y;)
                    })
                    .collect();
                body.push(quote! {
                    let #l = #aik * #inv;
                    #(#upd)*
                });
            }
        }
    }
}

/// Rows k and i swapped over `cols`: by selects on the pivot test where `cond` (the c-th decision kept in `swC` when `kept` counts
/// them), else unconditionally.
fn swap_rows(
    k: usize,
    i: usize,
    cond: bool,
    cols: &[usize],
    body: &mut Vec<TokenStream>,
    kept: Option<&mut usize>,
    fl: Flavour,
) {
    if !cond {
        let swaps: Vec<TokenStream> = cols
            .iter()
            .map(|&j| {
                let (x, y) = (a(k, j), a(i, j));
                quote!(core::mem::swap(&mut #x, &mut #y);)
            })
            .collect();
        body.push(quote!(#(#swaps)*));
        return;
    }
    let (ak, ai) = (a(k, k), a(i, k));
    // Selects rather than a branch: which row wins depends on the state, and mispredicted branches cost more than the selects.
    let swaps: Vec<TokenStream> = cols
        .iter()
        .map(|&j| {
            let (x, y) = (a(k, j), a(i, j));
            let (sx, sy) = (
                fl.sel(quote!(swap), quote!(#y), quote!(#x)),
                fl.sel(quote!(swap), quote!(t), quote!(#y)),
            );
            quote! {
                let t = #x;
                #x = #sx;
                #y = #sy;
            }
        })
        .collect();
    let test = fl.cmp(quote!(#ai.abs()), ">=", quote!(#ak.abs()));
    body.push(quote! {
        let swap = #test;
        #(#swaps)*
    });
    if let Some(kept) = kept {
        let sw = format_ident!("sw{}", *kept);
        *kept += 1;
        body.push(quote!(let #sw = swap;));
    }
}

/// The refusal when the pivot ratio is below the tolerance.
fn ratio_check(iface: &TokenStream, fl: Flavour) -> TokenStream {
    match fl {
        Flavour::Scalar => quote! {
            let ratio = if pmax > 0.0 { pmin / pmax } else { 0.0 };
            if ratio < #iface SINGULARITY_TOLERANCE {
                return Err(#iface LawError::Singular { margin: ratio });
            }
        },
        Flavour::Lanes => quote! {
            let zero = ::feedlin_model::F2::ZERO;
            let ratio = ::feedlin_model::F2::select(pmax.gt(zero), pmin / pmax, zero);
            let low = ratio.lt(::feedlin_model::F2::splat(#iface SINGULARITY_TOLERANCE));
            if low.any() {
                let margin = ratio.lane(if low.lane(0) { 0 } else { 1 });
                return Err(#iface LawError::Singular { margin });
            }
        },
    }
}

/// Back substitution of the eliminated right-hand side `r(i)` with the upper factor `u(i, j)` (structurally nonzero entries in `pat`); the solution in `u0..`.
fn back_substitute(
    pat: &[Vec<bool>],
    body: &mut Vec<TokenStream>,
    r: &dyn Fn(usize) -> TokenStream,
    upper: &dyn Fn(usize, usize) -> TokenStream,
    inv: &dyn Fn(usize) -> TokenStream,
) -> Vec<Ident> {
    let n = pat.len();
    let mut outs = vec![];
    for i in (0..n).rev() {
        let u = format_ident!("u{}", i);
        let ri = r(i);
        let terms: Vec<TokenStream> = (i + 1..n)
            .filter(|&j| pat[i][j])
            .map(|j| {
                let (x, uj) = (upper(i, j), format_ident!("u{}", j));
                quote!(- #x * #uj)
            })
            .collect();
        let iv = inv(i);
        body.push(quote!(let #u = (#ri #(#terms)*) * #iv;));
        outs.push(u);
    }
    outs.reverse();
    outs
}

/// The finiteness test of the solution and the result.
fn finish(
    outs: &[Ident],
    iface: &TokenStream,
    ft: &TokenStream,
    nn: &proc_macro2::Literal,
    fl: Flavour,
) -> TokenStream {
    let v = fl.vector(ft, nn, outs);
    quote! {
        let u = #v;
        if u.iter().all(|v| v.is_finite()) {
            Ok(u)
        } else {
            Err(#iface LawError::NonFinite)
        }
    }
}

/// The statements of the fused solve of pattern `pat` up to the solution `u0..` (loads, finiteness test, equilibration, elimination with the
/// right-hand side, the margin's refusal, back substitution), the solution's names, the schedule and the final pattern.
/// With `keep_swaps`, the swap decisions are kept in `swC` ([`factor_solve_tokens`]).
fn fused_solve(
    pat: &[Vec<bool>],
    iface: &TokenStream,
    ft: &TokenStream,
    keep_swaps: bool,
    fl: Flavour,
) -> (Vec<TokenStream>, Vec<Ident>, Vec<Step>, Vec<Vec<bool>>) {
    let n = pat.len();
    let (steps, fin, touched) = schedule(pat);
    let mut body = vec![];
    let mut finite = vec![];
    load_matrix(pat, &touched, &mut body, &mut finite, true, fl);
    body.push(quote! {
        // `&`, not `&&`: one test of all flags instead of a branch per entry.
        if !(#(#finite)&*) {
            return Err(#iface LawError::NonFinite);
        }
    });
    equilibrate(pat, &mut body, true, fl);
    eliminate(n, ft, &steps, &mut body, true, keep_swaps, fl);
    body.push(ratio_check(iface, fl));
    let outs = back_substitute(
        &fin,
        &mut body,
        &|i| {
            let r = a(i, n);
            quote!(#r)
        },
        &|i, j| {
            let x = a(i, j);
            quote!(#x)
        },
        &|i| {
            let v = format_ident!("inv{}", i);
            quote!(#v)
        },
    );
    (body, outs, steps, fin)
}

/// Tokens of `pub fn NAME(a: &SMatrix<F, N, N>, rhs: &SVector<F, N>) -> Result<SVector<F, N>, LawError>` for matrices of pattern `pat`, in the float type `ft`, with the error type and tolerance under the path prefix `iface` (`::feedlin_model::` or nothing for self-contained modules).
/// Column `n` of the working rows holds the right-hand side, so forward substitution happens during elimination.
/// With a pattern that has structural zeros, the function reads only the entries the pattern allows (`what` says which matrices those are).
pub(crate) fn solve_tokens(
    pat: &[Vec<bool>],
    name: &Ident,
    what: &str,
    iface: &TokenStream,
    ft: &TokenStream,
    fl: Flavour,
) -> TokenStream {
    let n = pat.len();
    let nn = proc_macro2::Literal::usize_unsuffixed(n);
    let (mut body, outs, _, _) = fused_solve(pat, iface, ft, false, fl);
    body.push(finish(&outs, iface, ft, &nn, fl));
    let (mty, vty) = fl.types(ft, &nn);
    let doc = if has_zeros(pat) {
        format!(
            " Solves a u = rhs for {what} ({n} x {n}): the generic `solve` of the interface (row-equilibrated LU with partial pivoting, refusing when the pivot ratio is below `SINGULARITY_TOLERANCE` or anything is not finite), unrolled, with the structural zeros of that matrix skipped (only its structurally nonzero entries are read)."
        )
    } else {
        format!(
            " Solves a u = rhs for this model's {n} x {n} decoupling matrices: the generic `solve` of the interface (row-equilibrated LU with partial pivoting, refusing when the pivot ratio is below `SINGULARITY_TOLERANCE` or anything is not finite), unrolled for N = {n}."
        )
    };
    // An unconditional swap can move a structural zero into a row where it is not read again.
    let extra = if has_zeros(pat) {
        quote!(unused_assignments,)
    } else {
        quote!()
    };
    quote! {
        #[doc = #doc]
        #[inline]
        #[allow(clippy::all, unused_mut, #extra reason = "generated straight-line code")]
        pub fn #name(
            a: &#mty,
            rhs: &#vty,
        ) -> Result<#vty, #iface LawError> {
            #(#body)*
        }
    }
}

/// The names of the factors [`factor_solve_tokens`] keeps, in schedule order, and where each upper entry sits.
struct Factors {
    scales: Vec<Ident>,
    invs: Vec<Ident>,
    /// Decisions of the conditional swaps.
    swaps: Vec<Ident>,
    /// Multipliers of the eliminations.
    muls: Vec<Ident>,
    /// Upper entries row by row, and their (row, column).
    uppers: Vec<Ident>,
    upper_at: Vec<(usize, usize)>,
}

impl Factors {
    fn new(n: usize, steps: &[Step], fin: &[Vec<bool>]) -> Factors {
        let swaps: Vec<Ident> = (0..steps
            .iter()
            .filter(|s| matches!(s, Step::Swap { cond: true, .. }))
            .count())
            .map(|c| format_ident!("sw{}", c))
            .collect();
        let muls: Vec<Ident> = steps
            .iter()
            .filter_map(|s| match s {
                Step::Elim { i, k, .. } => Some(format_ident!("l{}_{}", i, k)),
                _ => None,
            })
            .collect();
        let upper_at: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .filter(|&(i, j)| fin[i][j])
            .collect();
        Factors {
            scales: (0..n).map(|i| format_ident!("s{}", i)).collect(),
            invs: (0..n).map(|i| format_ident!("inv{}", i)).collect(),
            swaps,
            muls,
            uppers: upper_at.iter().map(|&(i, j)| a(i, j)).collect(),
            upper_at,
        }
    }

    /// The struct's field declarations and their initialisers from the fused solve's locals.
    fn fields(
        &self,
        ft: &TokenStream,
        nn: &proc_macro2::Literal,
        fl: Flavour,
    ) -> (Vec<TokenStream>, Vec<TokenStream>) {
        let (scales, invs) = (&self.scales, &self.invs);
        let (ns, nl, nu) = (
            lit(self.swaps.len()),
            lit(self.muls.len()),
            lit(self.upper_at.len()),
        );
        // Kinds of factor a pattern has none of (no conditional swap, no multiplier, no upper entry: a diagonal beta) get no field.
        let mut decls = vec![quote!(s: [#ft; #nn])];
        let mut inits = vec![quote!(s: [#(#scales),*])];
        for (field, kind, vals, len) in [
            (quote!(sw), fl.decision(), &self.swaps, &ns),
            (quote!(l), ft.clone(), &self.muls, &nl),
            (quote!(u), ft.clone(), &self.uppers, &nu),
        ] {
            if !vals.is_empty() {
                decls.push(quote!(#field: [#kind; #len]));
                inits.push(quote!(#field: [#(#vals),*]));
            }
        }
        decls.push(quote!(inv: [#ft; #nn]));
        inits.push(quote!(inv: [#(#invs),*]));
        (decls, inits)
    }
}

/// The body of `TY::solve`: the right-hand side's statements of the fused solve, with the factors read from `self`.
fn replay_tokens(
    n: usize,
    steps: &[Step],
    fin: &[Vec<bool>],
    f: &Factors,
    iface: &TokenStream,
    ft: &TokenStream,
    fl: Flavour,
) -> Vec<TokenStream> {
    let nn = proc_macro2::Literal::usize_unsuffixed(n);
    let r = |i: usize| format_ident!("r{}", i);
    let mut replay = vec![];
    let rs: Vec<Ident> = (0..n).map(r).collect();
    let idx: Vec<proc_macro2::Literal> = (0..n).map(lit).collect();
    replay.push(quote! {
        #(let mut #rs = rhs[#idx];)*
        if !(#(#rs.is_finite())&*) {
            return Err(#iface LawError::NonFinite);
        }
        #(#rs *= self.s[#idx];)*
    });
    let (mut c_sw, mut c_l) = (0usize, 0usize);
    for st in steps {
        match st {
            Step::Swap { k, i, cond, .. } => {
                let (x, y) = (r(*k), r(*i));
                if *cond {
                    let c = lit(c_sw);
                    c_sw += 1;
                    let (sx, sy) = (
                        fl.sel(quote!(swap), quote!(#y), quote!(#x)),
                        fl.sel(quote!(swap), quote!(t), quote!(#y)),
                    );
                    replay.push(quote! {
                        let swap = self.sw[#c];
                        let t = #x;
                        #x = #sx;
                        #y = #sy;
                    });
                } else {
                    replay.push(quote!(core::mem::swap(&mut #x, &mut #y);));
                }
            }
            Step::Pivot(_) => {}
            Step::Elim { i, k, .. } => {
                let (x, y, c) = (r(*i), r(*k), lit(c_l));
                c_l += 1;
                replay.push(quote!(#x -= self.l[#c] * #y;));
            }
        }
    }
    let outs_replay = back_substitute(
        fin,
        &mut replay,
        &|i| {
            let v = r(i);
            quote!(#v)
        },
        &|i, j| {
            let c = lit(f
                .upper_at
                .iter()
                .position(|&p| p == (i, j))
                .expect("an upper entry"));
            quote!(self.u[#c])
        },
        &|i| {
            let c = lit(i);
            quote!(self.inv[#c])
        },
    );
    replay.push(finish(&outs_replay, iface, ft, &nn, fl));
    replay
}

/// Tokens of `pub fn NAME(a, rhs) -> Result<(SVector, TY), LawError>`, the solve of [`solve_tokens`] for pattern `pat` that also returns its factors,
/// and of `pub struct TY` with `TY::solve(&self, rhs)`, which solves with the same matrix for another right-hand side: the right-hand-side half of
/// the fused solve (scaling, the recorded swaps, the eliminations, back substitution), in the same order, so the result is bit for bit what the
/// fused solve gives for that right-hand side. Both are `#[inline(always)]`: with two call sites in one binary (the benchmark's two steps) LLVM
/// stopped inlining them, the factors then went through memory, and the tri-rotor step took 337 instead of 300 ns.
pub(crate) fn factor_solve_tokens(
    pat: &[Vec<bool>],
    name: &Ident,
    ty: &Ident,
    what: &str,
    iface: &TokenStream,
    ft: &TokenStream,
    fl: Flavour,
) -> TokenStream {
    let n = pat.len();
    let nn = proc_macro2::Literal::usize_unsuffixed(n);
    let (mut body, outs, steps, fin) = fused_solve(pat, iface, ft, true, fl);
    let (mty, vty) = fl.types(ft, &nn);
    // The factors, in schedule order: multipliers of the eliminations, conditional swaps, upper entries row by row.
    let f = Factors::new(n, &steps, &fin);
    let (decls, inits) = f.fields(ft, &nn, fl);
    body.push(quote! {
        let factors = #ty { #(#inits),* };
    });
    let replay = replay_tokens(n, &steps, &fin, &f, iface, ft, fl);
    let vv = fl.vector(ft, &nn, &outs);
    let doc_fn = format!(
        " Solves a u = rhs for {what} ({n} x {n}) as `{solve}` does, bit for bit, and also returns the factorisation, so that a second right-hand side with the same matrix costs only its substitutions ([`{ty}::solve`]): the two-stage law solves for u and then for u', whose right-hand side needs u.",
        solve = if has_zeros(pat) { "the pattern-specialised solve".to_string() } else { solve_name(n).to_string() }
    );
    let doc_ty = format!(" The factorisation of {what} ({n} x {n}) that `{name}` computed: row scales, the decisions of its {} conditional row swaps, {} multipliers, {} entries of the upper factor and the pivot reciprocals.", f.swaps.len(), f.muls.len(), f.upper_at.len());
    let extra = if has_zeros(pat) {
        quote!(unused_assignments,)
    } else {
        quote!()
    };
    quote! {
        #[doc = #doc_ty]
        #[derive(Clone, Copy, Debug)]
        pub struct #ty { #(#decls),* }

        impl #ty {
            /// Solves a u = rhs with the factorised matrix: the same bits as the fused solve for this right-hand side, refusing (never NaN) where anything is not finite.
            #[inline(always)]
            #[allow(clippy::all, unused_mut, reason = "generated straight-line code")]
            pub fn solve(
                &self,
                rhs: &#vty,
            ) -> Result<#vty, #iface LawError> {
                #(#replay)*
            }
        }

        #[doc = #doc_fn]
        #[inline(always)]
        #[allow(clippy::all, unused_mut, #extra reason = "generated straight-line code")]
        pub fn #name(
            a: &#mty,
            rhs: &#vty,
        ) -> Result<(#vty, #ty), #iface LawError> {
            #(#body)*
            let u = #vv;
            if u.iter().all(|v| v.is_finite()) {
                Ok((u, factors))
            } else {
                Err(#iface LawError::NonFinite)
            }
        }
    }
}

fn lit(i: usize) -> proc_macro2::Literal {
    proc_macro2::Literal::usize_unsuffixed(i)
}
