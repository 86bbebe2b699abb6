//! Token generator for a fully unrolled N x N linear solve: row equilibration, LU with partial pivoting and the singularity margin, in straight-line code on locals.
//!
//! Semantics are those of the generic `solve` of feedlin-model (same error cases, same pivot choice, same margin); the differences are speed:
//! no loops or index arithmetic, one reciprocal per pivot instead of a division per multiplier, and the right-hand side eliminated together with the matrix, so no permutation is kept.

use proc_macro2::{Ident, TokenStream};
use quote::{format_ident, quote};

fn a(i: usize, j: usize) -> Ident {
    format_ident!("a{}_{}", i, j)
}

/// Tokens of `pub fn NAME(a: &SMatrix<F, N, N>, rhs: &SVector<F, N>) -> Result<SVector<F, N>, LawError>`, in the float type `ft`, with the error type and tolerance under the path prefix `iface` (`::feedlin_model::` or nothing for self-contained modules).
/// Column `n` of the working rows holds the right-hand side, so forward substitution happens during elimination.
/// Up to this size the solve is unrolled; beyond it the straight-line code (about n^3 / 3 statements) would cost more compile time than it saves.
pub const MAX_UNROLLED: usize = 8;

/// The solve function a law of size `n` calls: an unrolled one (whose tokens [`solve_tokens`] makes) up to [`MAX_UNROLLED`], the interface's generic one beyond.
pub fn solve_path(n: usize, iface: &TokenStream) -> TokenStream {
    if n <= MAX_UNROLLED {
        let f = solve_name(n);
        quote!(#f)
    } else {
        quote!(#iface solve)
    }
}

/// Name of the unrolled solve for size `n`.
pub fn solve_name(n: usize) -> Ident {
    format_ident!("lu_solve{}", n)
}

pub fn solve_tokens(n: usize, name: &Ident, iface: &TokenStream, ft: &TokenStream) -> TokenStream {
    let nn = proc_macro2::Literal::usize_unsuffixed(n);
    let mut body = vec![];
    // Inputs and the finiteness check.
    let mut finite = vec![];
    for i in 0..n {
        for j in 0..n {
            let v = a(i, j);
            let (il, jl) = (lit(i), lit(j));
            body.push(quote!(let mut #v = a[(#il, #jl)];));
            finite.push(quote!(#v.is_finite()));
        }
        let r = a(i, n);
        let il = lit(i);
        body.push(quote!(let mut #r = rhs[#il];));
        finite.push(quote!(#r.is_finite()));
    }
    body.push(quote! {
        // `&`, not `&&`: one test of all flags instead of a branch per entry.
        if !(#(#finite)&*) {
            return Err(#iface LawError::NonFinite);
        }
    });
    // Row equilibration: the pivot ratio is then scale-free.
    for i in 0..n {
        let cols: Vec<Ident> = (0..n).map(|j| a(i, j)).collect();
        let first = &cols[0];
        let rest = &cols[1..];
        let s = format_ident!("s{}", i);
        let row: Vec<Ident> = (0..=n).map(|j| a(i, j)).collect();
        // Plain comparisons rather than f64::max: the inputs are finite here, and max's NaN handling costs several instructions per step of this chain.
        let mut amax = quote!(#first.abs());
        for c in rest {
            amax = quote!({ let m = #amax; let c = #c.abs(); if c > m { c } else { m } });
        }
        body.push(quote! {
            let #s = #amax;
            let #s = if #s > 0.0 { 1.0 / #s } else { 1.0 };
            #(#row *= #s;)*
        });
    }
    body.push(quote! {
        let mut pmin = #ft::INFINITY;
        let mut pmax: #ft = 0.0;
    });
    for k in 0..n {
        // Partial pivoting: the largest magnitude in column k (the last one on ties, as the generic solve).
        for i in k + 1..n {
            let (ak, ai) = (a(k, k), a(i, k));
            // Selects rather than a branch: which row wins depends on the state, and mispredicted branches cost more than the selects.
            let swaps: Vec<TokenStream> = (k..=n)
                .map(|j| {
                    let (x, y) = (a(k, j), a(i, j));
                    quote! {
                        let t = #x;
                        #x = if swap { #y } else { #x };
                        #y = if swap { t } else { #y };
                    }
                })
                .collect();
            body.push(quote! {
                let swap = #ai.abs() >= #ak.abs();
                #(#swaps)*
            });
        }
        let d = a(k, k);
        let inv = format_ident!("inv{}", k);
        body.push(quote! {
            let d = #d.abs();
            pmin = if d < pmin { d } else { pmin };
            pmax = if d > pmax { d } else { pmax };
            let #inv = 1.0 / #d;
        });
        for i in k + 1..n {
            let l = format_ident!("l{}_{}", i, k);
            let aik = a(i, k);
            let upd: Vec<TokenStream> = (k + 1..=n)
                .map(|j| {
                    let (x, y) = (a(i, j), a(k, j));
                    quote!(#x -= #l * #y;)
                })
                .collect();
            body.push(quote! {
                let #l = #aik * #inv;
                #(#upd)*
            });
        }
    }
    body.push(quote! {
        let ratio = if pmax > 0.0 { pmin / pmax } else { 0.0 };
        if ratio < #iface SINGULARITY_TOLERANCE {
            return Err(#iface LawError::Singular { margin: ratio });
        }
    });
    // Back substitution on the eliminated right-hand side.
    let mut outs = vec![];
    for i in (0..n).rev() {
        let u = format_ident!("u{}", i);
        let r = a(i, n);
        let terms: Vec<TokenStream> = (i + 1..n)
            .map(|j| {
                let (x, uj) = (a(i, j), format_ident!("u{}", j));
                quote!(- #x * #uj)
            })
            .collect();
        let inv = format_ident!("inv{}", i);
        body.push(quote!(let #u = (#r #(#terms)*) * #inv;));
        outs.push(u);
    }
    outs.reverse();
    let doc = format!(
        " Solves a u = rhs for this model's {n} x {n} decoupling matrices: the generic `solve` of the interface (row-equilibrated LU with partial pivoting, refusing when the pivot ratio is below `SINGULARITY_TOLERANCE` or anything is not finite), unrolled for N = {n}."
    );
    quote! {
        #[doc = #doc]
        #[inline]
        #[allow(clippy::all, unused_mut, reason = "generated straight-line code")]
        pub fn #name(
            a: &nalgebra::SMatrix<#ft, #nn, #nn>,
            rhs: &nalgebra::SVector<#ft, #nn>,
        ) -> Result<nalgebra::SVector<#ft, #nn>, #iface LawError> {
            #(#body)*
            let u = nalgebra::SVector::<#ft, #nn>::from([#(#outs),*]);
            if u.iter().all(|v| v.is_finite()) {
                Ok(u)
            } else {
                Err(#iface LawError::NonFinite)
            }
        }
    }
}

fn lit(i: usize) -> proc_macro2::Literal {
    proc_macro2::Literal::usize_unsuffixed(i)
}
