//! Property tests without symbolica: the exact printer inverts the parser, identifier sanitising is injective and always gives a Rust identifier,
//! and text from a spec cannot break a doc comment or the generated file's header.

use feedlin_codegen::expr;
use feedlin_codegen::expr::ident::{doc_text, ident, ident_text, is_name, printable};
use feedlin_codegen::expr::pretty;
use feedlin_codegen::front::model::{Kind, Symbol};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const NAMES: &[&str] = &["x", "y", "theta", "fn", "self_"];

fn syms() -> Vec<Symbol> {
    NAMES
        .iter()
        .map(|n| Symbol {
            name: n.to_string(),
            kind: Kind::State,
            desc: String::new(),
            default: 0.0,
            line: 1,
        })
        .collect()
}

fn lookup(n: &str) -> Option<expr::SymId> {
    NAMES.iter().position(|m| *m == n).map(expr::SymId::new)
}

/// A deterministic runner: the same cases on every run, no failure files written.
fn runner(cases: u32) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

/// Random expression text in the spec grammar, with redundant parentheses, signs and literal spellings (`0.250`, `1e-3`, `12E2`).
fn expr_text() -> impl Strategy<Value = String> {
    let leaf = prop_oneof![
        prop::sample::select(NAMES).prop_map(str::to_string),
        (0u32..2000).prop_map(|n| n.to_string()),
        (0u32..1000, 1u32..4).prop_map(|(n, k)| format!("{}.{:0k$}", n / 10, n, k = k as usize)),
        (1u32..99, -20i32..20).prop_map(|(m, e)| format!("{m}e{e}")),
        Just("0.250".to_string()),
        Just("12E2".to_string()),
    ];
    leaf.prop_recursive(6, 64, 4, |inner| {
        prop_oneof![
            (
                inner.clone(),
                prop::sample::select(&["+", "-", "*", "/", "^"][..]),
                inner.clone()
            )
                .prop_map(|(a, op, b)| format!("{a} {op} {b}")),
            inner.clone().prop_map(|a| format!("({a})")),
            inner.clone().prop_map(|a| format!("-{a}")),
            (
                prop::sample::select(
                    &["sin", "cos", "tan", "exp", "log", "sqrt", "atan", "sinh", "cosh", "tanh"][..]
                ),
                inner
            )
                .prop_map(|(f, a)| format!("{f}({a})")),
        ]
    })
}

#[test]
fn parse_of_the_exact_print_gives_back_the_same_tree() {
    let syms = syms();
    runner(3000)
        .run(&expr_text(), |text| {
            let Ok(e) = expr::parse(&text, &lookup, false) else {
                return Ok(());
            };
            let printed = pretty::exact(&e, &syms);
            let back = expr::parse(&printed, &lookup, false);
            prop_assert_eq!(
                back.as_ref(),
                Ok(&e),
                "text {:?} printed as {:?}",
                text,
                printed
            );
            Ok(())
        })
        .unwrap();
}

/// Names of the spec grammar, biased towards keywords and the names raw identifiers cannot spell, and their underscore variants.
fn spec_name() -> impl Strategy<Value = String> {
    let special = prop::sample::select(
        &[
            "self", "Self", "super", "crate", "_", "fn", "type", "r", "gen", "async", "union",
            "static",
        ][..],
    );
    prop_oneof![
        "[A-Za-z_][A-Za-z0-9_]{0,6}",
        (special, 0usize..3).prop_map(|(s, k)| format!("{s}{}", "_".repeat(k))),
    ]
}

#[test]
fn sanitised_identifiers_are_valid_rust_and_distinct_for_distinct_names() {
    runner(5000)
        .run(&(spec_name(), spec_name()), |(a, b)| {
            prop_assert!(is_name(&a));
            let (ia, ib) = (ident_text(&a), ident_text(&b));
            prop_assert!(
                syn::parse_str::<syn::Ident>(&ia).is_ok(),
                "{:?} -> {:?} is not an identifier",
                a,
                ia
            );
            prop_assert_eq!(ident(&a).to_string(), ia.clone());
            prop_assert_eq!(a == b, ia == ib, "{:?} and {:?} both become {:?}", a, b, ia);
            Ok(())
        })
        .unwrap();
}

#[test]
fn any_text_sanitises_to_a_valid_identifier() {
    runner(2000)
        .run(&any::<String>(), |s| {
            let t = ident_text(&s);
            prop_assert!(
                syn::parse_str::<syn::Ident>(&t).is_ok(),
                "{:?} -> {:?}",
                s,
                t
            );
            Ok(())
        })
        .unwrap();
}

/// Text mixing ordinary characters with the ones that break comments (CR, bidi overrides, `*/`, lines starting with `/` or `!`).
fn hostile_text() -> impl Strategy<Value = String> {
    let piece = prop_oneof![
        "[ -~]{0,8}",
        prop::sample::select(
            &[
                "\r", "\n", "\r\n", "\u{202e}", "\u{2066}", "\u{2028}", "\u{0}", "*/", "/*", "\n/",
                "\n!", "\"", "\\", "\u{85}", "\t"
            ][..]
        )
        .prop_map(str::to_string),
        any::<char>().prop_map(|c| c.to_string()),
    ];
    prop::collection::vec(piece, 0..12).prop_map(|v| v.concat())
}

#[test]
fn doc_text_survives_formatting_as_one_doc_attribute() {
    runner(2000)
        .run(&hostile_text(), |s| {
            let doc = doc_text(&s);
            let file: syn::File = syn::parse_quote! { #[doc = #doc] pub fn f() {} };
            let text = prettyplease::unparse(&file);
            prop_assert!(
                !text.contains('\r')
                    && !text
                        .chars()
                        .any(feedlin_codegen::expr::ident::is_unsafe_char),
                "{:?}",
                text
            );
            let back: syn::File =
                syn::parse_str(&text).map_err(|e| TestCaseError::fail(format!("{e}: {text}")))?;
            prop_assert_eq!(back.items.len(), 1);
            let syn::Item::Fn(f) = &back.items[0] else {
                return Err(TestCaseError::fail("not a fn"));
            };
            let docs: Vec<String> = f
                .attrs
                .iter()
                .filter_map(|a| match &a.meta {
                    syn::Meta::NameValue(nv) if nv.path.is_ident("doc") => match &nv.value {
                        syn::Expr::Lit(syn::ExprLit {
                            lit: syn::Lit::Str(l),
                            ..
                        }) => Some(l.value()),
                        _ => None,
                    },
                    _ => None,
                })
                .collect();
            // prettyplease trims trailing whitespace of a doc line; nothing else may change.
            let trim = |s: &str| s.lines().map(str::trim_end).collect::<Vec<_>>().join("\n");
            prop_assert_eq!(trim(&docs.join("\n")), trim(&doc));
            Ok(())
        })
        .unwrap();
}

#[test]
fn a_spec_path_cannot_add_lines_to_the_generated_header() {
    runner(2000)
        .run(&hostile_text(), |path| {
            let code = feedlin_codegen::backend::rust::render::render(
                &path,
                &quote::quote!(
                    pub fn f() {}
                ),
            )
            .unwrap();
            let header = code.lines().next().unwrap_or("");
            prop_assert!(header.starts_with("// @generated by feedlin-codegen from "));
            prop_assert!(
                header.ends_with("Do not edit; edit the spec and run cargo build."),
                "{:?}",
                header
            );
            prop_assert_eq!(code.lines().count(), 2, "{:?}", code);
            prop_assert!(!printable(&path, false).contains('\n'));
            Ok(())
        })
        .unwrap();
}
