//! Emission safety: turns spec names into valid, unique Rust identifiers and spec text into text that cannot break a comment, doc string or literal.
//!
//! Used by [`crate::front::model`] (which rejects what cannot be made safe, with a location), [`crate::backend::rust`] and [`crate::backend::rust::render`].

use proc_macro2::{Ident, Span};

/// Keywords of every edition that may be written as raw identifiers (`r#fn`).
const RAW_KEYWORDS: &[&str] = &[
    "as", "break", "const", "continue", "else", "enum", "extern", "false", "fn", "for", "if",
    "impl", "in", "let", "loop", "match", "mod", "move", "mut", "pub", "ref", "return", "static",
    "struct", "trait", "true", "type", "unsafe", "use", "where", "while", "async", "await", "dyn",
    "abstract", "become", "box", "do", "final", "macro", "override", "priv", "typeof", "unsized",
    "virtual", "yield", "try", "gen",
];

/// Names that cannot be raw identifiers; they (and every name made of one of them followed by underscores) get one more `_`.
const NOT_RAW: &[&str] = &["self", "Self", "super", "crate", "_"];

/// True for a model name (a spec's file stem, which names the generated module): a lowercase ASCII letter or `_`, then lowercase letters, digits and `_`.
pub fn is_module_name(stem: &str) -> bool {
    stem.chars()
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c == '_')
        && stem
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

/// True for a name of the spec grammar: an ASCII letter or `_`, then ASCII letters, digits and `_`.
pub fn is_name(name: &str) -> bool {
    name.chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The Rust spelling of a spec name: the name itself, `r#name` for keywords, or `name_` for the names raw identifiers cannot spell.
///
/// Injective on the spec grammar ([`is_name`]): a name of the form `self`, `self_`, `self__`, ... (likewise `Self`, `super`, `crate`, `_`)
/// gets one more trailing `_`, so `self` and `self_` become `self_` and `self__`; every other name keeps its own spelling.
/// Text outside the grammar (never produced by a validated model) is hex-encoded behind the prefix `__nonname_`, which is still a valid identifier.
pub fn ident_text(name: &str) -> String {
    if !is_name(name) {
        let hex: String = name.bytes().map(|b| format!("{b:02x}")).collect();
        return format!("__nonname_{hex}");
    }
    let stem = name.trim_end_matches('_');
    let underscores_only = stem.is_empty();
    if NOT_RAW.contains(&stem) || (underscores_only && !name.is_empty()) {
        return format!("{name}_");
    }
    if RAW_KEYWORDS.contains(&name) {
        return format!("r#{name}");
    }
    name.to_string()
}

/// [`ident_text`] as a token.
pub fn ident(name: &str) -> Ident {
    let text = ident_text(name);
    match text.strip_prefix("r#") {
        Some(raw) => Ident::new_raw(raw, Span::call_site()),
        None => Ident::new(&text, Span::call_site()),
    }
}

/// Characters a spec text may not carry into generated code: control characters other than tab and newline (a carriage return ends a doc comment for rustc),
/// the bidirectional overrides and isolates rustc rejects (U+202A-U+202E, U+2066-U+2069), invisible marks and line separators.
pub fn is_unsafe_char(c: char) -> bool {
    (c.is_control() && c != '\n' && c != '\t')
        || matches!(c, '\u{202A}'..='\u{202E}' | '\u{2066}'..='\u{2069}' | '\u{200B}'..='\u{200F}' | '\u{2028}' | '\u{2029}' | '\u{FEFF}')
}

/// The byte offset and value of the first character of `s` that [`is_unsafe_char`] refuses.
pub fn first_unsafe_char(s: &str) -> Option<(usize, char)> {
    s.char_indices().find(|&(_, c)| is_unsafe_char(c))
}

/// Replaces every refused character by its `\u{...}` escape (and, with `keep_newlines` false, newlines and tabs as well), so the text fits on one comment line.
pub fn printable(s: &str, keep_newlines: bool) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        let newline_like = c == '\n' || c == '\t';
        if is_unsafe_char(c) || (newline_like && !keep_newlines) {
            out.push_str(&format!("\\u{{{:x}}}", c as u32));
        } else {
            out.push(c);
        }
    }
    out
}

/// Doc text: refused characters escaped, a leading space on every line so the rendered `///` comments read naturally.
pub fn doc_text(s: &str) -> String {
    printable(s, true)
        .lines()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_become_raw_and_unspellable_names_get_an_underscore() {
        assert_eq!(ident_text("fn"), "r#fn");
        assert_eq!(ident_text("self"), "self_");
        assert_eq!(ident_text("self_"), "self__");
        assert_eq!(ident_text("_"), "__");
        assert_eq!(ident_text("__"), "___");
        assert_eq!(ident_text("theta"), "theta");
        assert_eq!(ident_text("self_x"), "self_x");
        assert_eq!(ident("fn").to_string(), "r#fn");
    }

    #[test]
    fn refused_characters_are_escaped_and_newlines_dropped_from_one_line_text() {
        assert_eq!(printable("a\rb\u{202E}c", true), "a\\u{d}b\\u{202e}c");
        assert_eq!(printable("a\nb", false), "a\\u{a}b");
        assert_eq!(first_unsafe_char("ok\u{2066}"), Some((2, '\u{2066}')));
        assert_eq!(first_unsafe_char("tab\tand\nnewline"), None);
    }
}
