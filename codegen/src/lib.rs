//! feedlin-codegen: model spec (TOML) -> symbolic derivation (symbolica) -> optimized Rust feedback-linearising laws.
//!
//! Pipeline, one module per stage: [`spec`] reads the TOML, [`model`] resolves names and parses expressions, [`derive`] differentiates
//! (through [`sym`], the only module that touches symbolica), [`optimize`] builds the shared DAG, [`emit`] makes tokens and [`render`] the text.
//! [`report`] describes the derivation for people.

pub mod chain;
pub mod derive;
pub mod emit;
pub mod error;
pub mod expr;
pub mod lu;
pub mod model;
pub mod optimize;
pub mod pretty;
pub mod render;
pub mod report;
pub mod spec;
pub mod sym;

use error::{Diagnostic, Errors, SourceMap};
use std::path::{Path, PathBuf};

/// The generated output of one spec.
pub struct Generated {
    /// Model (and module) name: the file stem.
    pub name: String,
    /// Documentation for the model's `mod` item.
    pub module_doc: String,
    /// The Rust source of the module body.
    pub code: String,
    /// Derivation summary for `report`.
    pub report: report::Report,
    /// Non-fatal diagnostics.
    pub warnings: Vec<Diagnostic>,
}

/// Generates one model from spec text. `display_path` is how the spec is named in messages and generated comments (keep it relative).
pub fn generate(display_path: &str, text: &str, cas: &sym::Cas) -> Result<Generated, Errors> {
    let src = SourceMap::new(display_path, text);
    let stem = Path::new(display_path)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("model")
        .to_string();
    let mut errs = vec![];
    let valid = stem
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c == '_')
        && stem
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    if !valid {
        errs.push(src.error(0, format!("model file name `{stem}` must be a lowercase identifier (letters, digits, `_`): it names the generated module")));
    }
    let raw = spec::read(&src, &mut errs);
    let model = raw
        .as_ref()
        .and_then(|r| model::build(&stem, &src, r, &mut errs));
    let Some(model) = model.filter(|_| errs.is_empty()) else {
        return Err(Errors(errs));
    };
    let d = match derive::derive(cas, &model) {
        Ok(d) => d,
        Err(f) => {
            let mut diag = src.error(f.offset, f.message);
            diag.notes = f.notes;
            return Err(Errors(vec![diag]));
        }
    };
    let emitted = emit::emit(&model, &d, display_path);
    let code = render::render(display_path, &emitted.tokens).map_err(|e| {
        Errors(vec![src.error(
            0,
            format!("internal error: generated code does not parse: {e}"),
        )])
    })?;
    let report = report::Report::new(&model, &d, &emitted.ops);
    Ok(Generated {
        name: stem,
        module_doc: emitted.module_doc,
        code,
        report,
        warnings: d.warnings,
    })
}

/// What a directory compilation read and produced.
pub struct CompileReport {
    /// Every file read (for `rerun-if-changed`).
    pub inputs: Vec<PathBuf>,
    pub models: Vec<Generated>,
}

/// The spec files of a directory, sorted by name.
pub fn spec_files(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    Ok(v)
}

/// Generates every spec of `models_dir` into `out_dir` (one `NAME.rs` each plus `registry.rs`); writes nothing unless every spec succeeds, and leaves files whose content is unchanged untouched.
/// `display_prefix` replaces the directory in messages and generated comments (for example "models").
pub fn compile_dir(
    models_dir: &Path,
    display_prefix: &str,
    out_dir: &Path,
) -> Result<CompileReport, Errors> {
    let files = spec_files(models_dir).map_err(|e| Errors(vec![io_diag(models_dir, &e)]))?;
    let cas = sym::Cas::acquire()
        .map_err(|e| Errors(vec![plain(&models_dir.display().to_string(), e)]))?;
    let mut all_errs = vec![];
    let mut models = vec![];
    for f in &files {
        let name = f.file_name().and_then(|s| s.to_str()).unwrap_or_default();
        let display = format!("{display_prefix}/{name}");
        match std::fs::read_to_string(f) {
            Ok(text) => match generate(&display, &text, &cas) {
                Ok(g) => models.push(g),
                Err(e) => all_errs.extend(e.0),
            },
            Err(e) => all_errs.push(io_diag(f, &e)),
        }
    }
    if !all_errs.is_empty() {
        return Err(Errors(all_errs));
    }
    write_all(&models, out_dir).map_err(|e| Errors(vec![io_diag(out_dir, &e)]))?;
    let mut inputs = files;
    inputs.insert(0, models_dir.to_path_buf());
    Ok(CompileReport { inputs, models })
}

/// Writes each model's module and the registry.
pub fn write_all(models: &[Generated], out_dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    for g in models {
        write_if_changed(&out_dir.join(format!("{}.rs", g.name)), &g.code)?;
    }
    write_if_changed(&out_dir.join("registry.rs"), &render::registry(models))
}

fn write_if_changed(path: &Path, text: &str) -> std::io::Result<()> {
    if std::fs::read_to_string(path).is_ok_and(|old| old == text) {
        return Ok(());
    }
    // Write to a temporary file and rename, so a reader never sees half a file.
    let tmp = path.with_extension("rs.tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

fn io_diag(p: &Path, e: &std::io::Error) -> Diagnostic {
    plain(
        &p.display().to_string(),
        format!("cannot access {}: {e}", p.display()),
    )
}

fn plain(path: &str, msg: String) -> Diagnostic {
    Diagnostic {
        loc: error::Loc {
            path: path.to_string(),
            line: 1,
            col: 1,
            line_text: String::new(),
        },
        message: msg,
        notes: vec![],
        warning: false,
    }
}
