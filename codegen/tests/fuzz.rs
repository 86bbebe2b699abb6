//! Mutation fuzzing of the stages before symbolica (spec reading, model building, expression parsing), as a proptest campaign:
//! the seed corpus is every spec in models/ and codegen/tests/fixtures/err/, mutated by byte edits, dictionary tokens (nan, 1e400, deep nesting,
//! keywords, control and bidi characters...) and lines spliced from other seeds. Every input must give a model or located diagnostics, never a panic
//! or a stack overflow, and an accepted model must satisfy the limits the later stages rely on.
//!
//! `cargo test` runs a short deterministic campaign; `FEEDLIN_FUZZ_CASES=200000 FEEDLIN_FUZZ_SEED=7` runs a long one (see README).

use feedlin_codegen::decode;
use feedlin_codegen::error::SourceMap;
use feedlin_codegen::expr::ident;
use feedlin_codegen::front::{model, spec};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::collections::BTreeMap;
use std::path::Path;

/// Tokens inserted inside string values, where the expression parser and the text checks see them (TOML escapes such as `\\u202E` stay valid TOML).
const EXPRESSION_TOKENS: &[&str] = &[
    "nan",
    "inf",
    "1e400",
    "1e-400",
    "1e308*1e308",
    "exp(exp(100))",
    "(1/2)^(-5000)",
    "log(-1)",
    "10^(10^6)",
    "2^2^2^2^2^2",
    "x^1000",
    "/0",
    "/(1-1)",
    "self",
    "self_",
    "fn",
    "crate",
    "_",
    "Self",
    "\\r",
    "\\u202E",
    "\\u2066",
    "\\u2028",
    "\\u0085",
    "\\n/",
    "\u{202e}",
    "tan(tan(tan(tan(",
    "sin(",
    "atan2(",
    "abs(",
    "der(",
    ")",
    "(",
    "^",
    "-",
    "*",
    "/",
    ",",
    "e",
    "𝑒",
    "sec(",
    "0x10",
    "1_000",
    "..",
    "theta",
    "omega",
    "tau",
    "m",
    "+",
    " ",
    "1.5",
    "0",
    "*u",
    "*tau",
    "*x1",
    "sqrt(-",
    "^0.5",
    "^(-1)",
    "1/",
    "ẋ",
];

/// Tokens inserted anywhere, exercising the TOML reader and the spec's structure.
const STRUCTURE_TOKENS: &[&str] = &[
    "\n[actuators.drive]\n",
    "\n[actuators.states]\n",
    "\n[definitions]\n",
    "\n[parameters]\n",
    "\nself = 1\nself_ = 2\n",
    "\nfn = 1.0\n",
    "\nk = nan\n",
    "\nk = inf\n",
    "\nk = 1e400\n",
    "\nq = \"x\"\n",
    "\ny2 = \"theta\"\n",
    "=",
    "\n",
    "#",
    "\"",
    "'",
    "[",
    "]",
    "\r\n",
    ".",
];

fn seeds() -> Vec<(String, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut out = vec![];
    for dir in [root.join("../models"), root.join("tests/fixtures/err")] {
        for p in feedlin_codegen::spec_files(&dir).unwrap() {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            out.push((name, std::fs::read(&p).unwrap()));
        }
    }
    assert!(out.len() >= 20, "seed corpus missing: {}", out.len());
    out
}

#[derive(Clone, Debug)]
enum Mutation {
    Flip(usize, u8),
    /// An expression token inside a string.
    Insert(usize, usize),
    /// A structural token anywhere.
    Structure(usize, usize),
    /// Deep nesting inserted at a position: `depth` copies of one opener.
    Nest(usize, usize, usize),
    Delete(usize, usize),
    Duplicate(usize, usize),
    Splice(usize, usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => (any::<usize>(), prop_oneof![4 => 0x20u8..0x7f, 1 => any::<u8>()]).prop_map(|(a, b)| Mutation::Flip(a, b)),
        6 => (any::<usize>(), 0..EXPRESSION_TOKENS.len()).prop_map(|(a, d)| Mutation::Insert(a, d)),
        1 => (any::<usize>(), 0..STRUCTURE_TOKENS.len()).prop_map(|(a, d)| Mutation::Structure(a, d)),
        2 => (any::<usize>(), 0usize..4, prop_oneof![1usize..50, 90usize..130, 2000usize..20000]).prop_map(|(a, k, n)| Mutation::Nest(a, k, n)),
        1 => (any::<usize>(), 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
        1 => (any::<usize>(), 1usize..200).prop_map(|(a, n)| Mutation::Duplicate(a, n)),
        1 => (any::<usize>(), any::<usize>(), any::<usize>()).prop_map(|(a, s, l)| Mutation::Splice(a, s, l)),
    ]
}

/// Applies a mutation; positions are taken modulo the length, and strings are targeted often (after a quote) so mutations reach the expression parser.
fn apply(buf: &mut Vec<u8>, m: &Mutation, corpus: &[(String, Vec<u8>)]) {
    let len = buf.len().max(1);
    let quote_after = |buf: &[u8], a: usize| {
        // Just after the opening quote of a value (`= "`).
        let quotes: Vec<usize> = buf
            .windows(3)
            .enumerate()
            .filter(|(_, w)| w == b"= \"")
            .map(|(i, _)| i + 3)
            .collect();
        if quotes.is_empty() || a.is_multiple_of(8) {
            a % (buf.len() + 1)
        } else {
            quotes[a % quotes.len()]
        }
    };
    match *m {
        Mutation::Flip(a, b) => {
            if !buf.is_empty() {
                buf[a % len] = b
            }
        }
        Mutation::Insert(a, d) => {
            let at = quote_after(buf, a);
            buf.splice(at..at, EXPRESSION_TOKENS[d].bytes());
        }
        Mutation::Structure(a, d) => {
            let at = a % (buf.len() + 1);
            buf.splice(at..at, STRUCTURE_TOKENS[d].bytes());
        }
        Mutation::Nest(a, k, n) => {
            let opener = ["(", "sin(", "-", "2^"][k];
            let at = quote_after(buf, a);
            let mut s = opener.repeat(n);
            s.push('x');
            if opener.ends_with('(') {
                s.push_str(&")".repeat(n));
            }
            buf.splice(at..at, s.into_bytes());
        }
        Mutation::Delete(a, n) => {
            let at = a % len;
            let end = (at + n).min(buf.len());
            if at < end {
                buf.drain(at..end);
            }
        }
        Mutation::Duplicate(a, n) => {
            let at = a % len;
            let end = (at + n).min(buf.len());
            if at < end {
                let piece: Vec<u8> = buf[at..end].to_vec();
                buf.splice(end..end, piece);
            }
        }
        Mutation::Splice(a, s, l) => {
            let other = &corpus[s % corpus.len()].1;
            let lines: Vec<&[u8]> = other.split(|&b| b == b'\n').collect();
            let line = lines[l % lines.len()];
            let at = buf
                .iter()
                .enumerate()
                .filter(|(_, &b)| b == b'\n')
                .map(|(i, _)| i + 1)
                .nth(a % 40)
                .unwrap_or(buf.len());
            let mut ins = line.to_vec();
            ins.push(b'\n');
            buf.splice(at..at, ins);
        }
    }
}

/// Runs the stages before symbolica and checks their contract; returns the outcome class for the coverage table.
fn run_stages(name: &str, bytes: &[u8]) -> Result<String, String> {
    let path = format!("fuzz/{name}");
    let text = match decode(&path, bytes) {
        Ok(t) => t,
        Err(e) => return located(&e, "not UTF-8"),
    };
    let src = SourceMap::new(&path, &text);
    let mut errs = vec![];
    let Some(raw) = spec::read(&src, &mut errs) else {
        return located(&feedlin_codegen::error::Errors(errs), "invalid TOML");
    };
    let stem = name.trim_end_matches(".toml");
    let built = model::build(stem, &src, &raw, &mut errs);
    match built {
        Some(m) if errs.is_empty() => check_model(&m).map(|_| "accepted".to_string()),
        _ if errs.is_empty() => Err("model rejected without a diagnostic".into()),
        _ => {
            let first = errs[0].problem.code();
            located(
                &feedlin_codegen::error::Errors(errs),
                &format!("model: {first}"),
            )
        }
    }
}

fn located(e: &feedlin_codegen::error::Errors, class: &str) -> Result<String, String> {
    if e.0.is_empty() || e.0.iter().any(|d| d.loc.line == 0 || d.loc.col == 0) {
        return Err(format!("{class} without a location: {e}"));
    }
    let _ = e.to_string();
    Ok(class.to_string())
}

/// What the symbolic stage and the emitter rely on for an accepted model.
fn check_model(m: &model::Model) -> Result<(), String> {
    let mut idents = BTreeMap::new();
    for s in &m.syms {
        if !s.default.is_finite() {
            return Err(format!("non-finite default of `{}`", s.name));
        }
        if let Some(prev) = idents.insert(ident::ident_text(&s.name), &s.name) {
            return Err(format!("`{prev}` and `{}` sanitise alike", s.name));
        }
        if let Some((_, c)) = ident::first_unsafe_char(&s.desc) {
            return Err(format!("unsafe character {c:?} in a description"));
        }
    }
    if let Some((_, c)) = ident::first_unsafe_char(&m.doc) {
        return Err(format!("unsafe character {c:?} in the doc"));
    }
    let exprs = m.dynamics.iter().chain(&m.outputs).chain(
        m.actuators
            .iter()
            .flat_map(|a| a.dynamics.iter().chain(&a.drive).chain(&a.outputs)),
    );
    for n in exprs {
        let metrics = n.expr.metrics(&[]);
        if metrics.nodes > model::MAX_NODES
            || metrics.depth > model::MAX_DEPTH
            || metrics.symbolica_len > model::MAX_SYMBOLICA_LEN
        {
            return Err(format!("`{}` exceeds a limit: {metrics:?}", n.name));
        }
        if let Some(v) = n.expr.first_non_finite() {
            return Err(format!("`{}` holds the constant {v}", n.name));
        }
        if let Some((_, c)) = ident::first_unsafe_char(&n.text) {
            return Err(format!("unsafe character {c:?} in `{}`", n.name));
        }
    }
    Ok(())
}

#[test]
fn mutated_specs_get_a_model_or_located_errors_never_a_panic() {
    let corpus = seeds();
    let cases: u32 = std::env::var("FEEDLIN_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5000);
    let seed: u64 = std::env::var("FEEDLIN_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 200,
        ..Config::default()
    };
    let mut runner = TestRunner::new_with_rng(
        config,
        TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes),
    );
    let classes = std::cell::RefCell::new(BTreeMap::<String, usize>::new());
    let strategy = (0..corpus.len(), prop::collection::vec(mutation(), 1..5));
    runner
        .run(&strategy, |(i, muts)| {
            let (name, base) = &corpus[i];
            let mut buf = base.clone();
            for m in &muts {
                apply(&mut buf, m, &corpus);
            }
            let class = run_stages(name, &buf).map_err(TestCaseError::fail)?;
            *classes.borrow_mut().entry(class).or_default() += 1;
            Ok(())
        })
        .unwrap();
    let classes = classes.into_inner();
    eprintln!("outcome classes over {cases} mutated specs (shrinking runs included):");
    for (c, n) in &classes {
        eprintln!("  {n:6}  {c}");
    }
    // The campaign is only useful if mutations get past TOML parsing into model building and the expression parser.
    let total: usize = classes.values().sum();
    let deep: usize = classes
        .iter()
        .filter(|(c, _)| c.starts_with("model") || *c == "accepted")
        .map(|(_, n)| n)
        .sum();
    assert!(
        deep * 2 > total,
        "only {deep} of {total} mutants reached model building"
    );
    assert!(
        classes.get("accepted").copied().unwrap_or(0) * 50 > total,
        "too few mutants accepted: {classes:?}"
    );
}
