//! feedlin-codegen: model spec (TOML) -> symbolic derivation (symbolica) -> optimized feedback-linearising laws in Rust or C.
//!
//! One folder per stage, each reading only the ones before it: [`expr`] (expressions, parser, symbols, printing), [`front`] (the spec
//! read and resolved into a [`front::model::Model`]), [`symbolic`] (the only users of symbolica: equations of motion into a
//! [`symbolic::mechanics::Plant`], extension, derivation), [`analysis`] (zero dynamics, observability, the report), [`lower`] (the
//! plan of functions, their DAGs, the statement schedule of each body and the solves) and [`backend`] (the Rust and C printers behind
//! [`backend::Printer`], and the run-time evaluator's program). [`generate_for`] is the pipeline for every backend ([`generate_with`]
//! and [`generate_c`] name one); [`error`] holds the diagnostics.
//!
//! In a build script, use [`Builder`]:
//!
//! ```no_run
//! // build.rs
//! fn main() {
//!     if let Err(e) = feedlin_codegen::Builder::new().specs_dir("models").compile() {
//!         eprintln!("{e}");
//!         std::process::exit(1);
//!     }
//! }
//! ```
//! and in the crate: `feedlin_model::include_models!();`

#![allow(
    clippy::needless_doctest_main,
    reason = "the examples are build scripts, whose main is the point"
)]

pub mod analysis;
pub mod backend;
mod builder;
pub mod error;

pub mod expr;
pub mod front;
pub mod lower;
pub mod symbolic;

pub use backend::rust::{Float, Options};
pub use builder::{Builder, Lang};

use analysis::{report, zero_dynamics};
use backend::{c, rust};
use error::{Diagnostic, Errors, Problem, SourceMap};
use expr::ident;
use front::{model, spec};
use lower::plan;
use std::path::{Path, PathBuf};
use symbolic::{cas, derive, extend, mechanics};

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
    /// True when the module implements `feedlin_model::Model` (exports `MODEL`).
    pub has_model: bool,
    /// True when the file is a module of its own with its inner attributes (standalone, f32 or no_std output): the include file
    /// declares it `#[path = "NAME.rs"] pub mod NAME;` rather than including it.
    pub own_module: bool,
}

/// FNV-1a hash of a spec's text, as 16 hex digits (recorded in the generated `ModelInfo`, so run records name the exact spec).
pub fn spec_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Generates one model from spec text with the default options (f64, using feedlin-model). `display_path` is how the spec is named in messages and generated comments (keep it relative).
pub fn generate(display_path: &str, text: &str, cas: &cas::Cas) -> Result<Generated, Errors> {
    generate_with(display_path, text, cas, &Options::default())
}

/// Which backend prints the lowered program, with its options.
pub enum Backend<'o> {
    /// The Rust module (f64 or f32, std or no_std, standalone or on feedlin-model).
    Rust(&'o Options),
    /// The C99 header and source (`emit --lang c`).
    C(Float),
    /// The evaluator's program and model description (plants loaded at run time: the runtime's `--spec`, Python's `load`).
    Evaluator,
}

/// What a backend made of a spec.
pub enum Output {
    Rust(Generated),
    /// The model's name and its C files.
    C(String, c::CFiles),
    Program(backend::program::Loaded),
}

/// The pipeline, for every backend: spec -> model -> plant (equations of motion) -> (extended plant) -> derivation -> zero
/// dynamics -> plan -> lowered program -> the backend (Rust or C text, or the evaluator's program).
pub fn generate_for(
    display_path: &str,
    text: &str,
    cas: &cas::Cas,
    backend: Backend,
) -> Result<Output, Errors> {
    let src = SourceMap::new(display_path, text);
    let stage = Stage { src: &src, cas };
    let derived = stage.symbolic()?;
    let plan = plan::plan(&derived.plant.model, &derived.derivation);
    // The path is the user's: generated comments and strings get it with anything unprintable escaped.
    let shown = ident::printable(display_path, false);
    let (out, code) = stage.lower_and_emit(|| {
        let lowered = lower::lower(&derived.plant, &derived.derivation, &plan);
        let report = report::Report::new(
            &derived.plant,
            &derived.derivation,
            &derived.zero_dynamics,
            derived.extension.clone(),
            lowered.op_counts(),
        );
        let stages = ForBackend {
            derived: &derived,
            plan: &plan,
            lowered: &lowered,
            shown: &shown,
        };
        match backend {
            Backend::Rust(opts) => {
                let (emitted, code) = stages.rust(&report, &spec_hash(text), opts);
                (Made::Rust(report, emitted), code)
            }
            Backend::C(float) => (Made::C(stages.c(&report, float)), Ok(String::new())),
            Backend::Evaluator => {
                let loaded = stages.program(&report, &spec_hash(text));
                (Made::Program(loaded), Ok(String::new()))
            }
        }
    })?;
    Ok(match out {
        Made::Rust(report, emitted) => Output::Rust(Generated {
            name: derived.plant.model.name.clone(),
            module_doc: emitted.module_doc,
            code,
            report,
            warnings: derived.warnings,
            has_model: emitted.has_model,
            own_module: emitted.own_module,
        }),
        Made::C(files) => Output::C(derived.plant.model.name.clone(), files),
        Made::Program(loaded) => {
            Output::Program(loaded.map_err(|e| Errors(vec![plain(display_path, e)]))?)
        }
    })
}

/// A backend's result before the Rust text is formatted.
enum Made {
    Rust(report::Report, rust::Emitted),
    C(c::CFiles),
    Program(Result<backend::program::Loaded, String>),
}

/// Generates one model's Rust module from spec text ([`generate_for`] with [`Backend::Rust`]).
pub fn generate_with(
    display_path: &str,
    text: &str,
    cas: &cas::Cas,
    opts: &Options,
) -> Result<Generated, Errors> {
    match generate_for(display_path, text, cas, Backend::Rust(opts))? {
        Output::Rust(g) => Ok(g),
        _ => unreachable!("the Rust backend prints Rust"),
    }
}

/// The stages' results a backend prints from (the derivation, the plan, the lowered program, the spec's shown path).
struct ForBackend<'a> {
    derived: &'a Derived,
    plan: &'a plan::Plan,
    lowered: &'a lower::LoweredPlan<'a>,
    shown: &'a str,
}

impl ForBackend<'_> {
    /// The Rust module's items and its formatted text.
    fn rust(
        &self,
        report: &report::Report,
        hash: &str,
        opts: &Options,
    ) -> (rust::Emitted, Result<String, syn::Error>) {
        let d = self.derived;
        let mut emitted = rust::emit(
            &d.plant.model,
            self.plan,
            self.lowered,
            &d.zero_dynamics,
            self.shown,
            hash,
            opts,
        );
        if let Some(x) = &report.extension {
            emitted
                .tokens
                .extend(rust::extension::tokens(x, self.shown));
        }
        // The report rides along in the module, so `feedlin report MODEL` needs no generator (and no symbolica) at run time.
        emitted.tokens.extend(rust::report_items(report));
        let code = rust::render::render(self.shown, &emitted.tokens);
        (emitted, code)
    }

    /// The evaluator's program and description, with the generator's warnings.
    fn program(
        &self,
        report: &report::Report,
        hash: &str,
    ) -> Result<backend::program::Loaded, String> {
        let d = self.derived;
        backend::program::build(
            &d.plant.model,
            self.plan,
            self.lowered,
            report,
            &d.zero_dynamics,
            (self.shown, hash),
            d.warnings.clone(),
        )
    }

    /// The C header and source, with the report the Rust module embeds.
    fn c(&self, report: &report::Report, float: Float) -> c::CFiles {
        let d = self.derived;
        let mut files = c::emit(
            &d.plant.model,
            self.plan,
            self.lowered,
            &d.zero_dynamics,
            self.shown,
            float,
        );
        c::add_report(&mut files, &d.plant.model.name, &report.text());
        files
    }
}

/// The validated model of a spec after the mechanics stage (for a `[lagrangian]` spec: with the velocity rows M^-1 (Q - h) in its
/// dynamics, its equations of motion and, where q'' is written over it, the implicit inverse mass matrix), for tools and tests that
/// check the equations of motion by a route of their own.
pub fn equations_of_motion(
    display_path: &str,
    text: &str,
    cas: &cas::Cas,
) -> Result<mechanics::Plant, Errors> {
    let src = SourceMap::new(display_path, text);
    let (_, model) = read_model(&src)?;
    let stage = Stage { src: &src, cas };
    cas.begin();
    stage.derive("deriving the equations of motion", || {
        mechanics::equations(cas, model)
    })
}

/// Generates the C99 header and source of one model (`emit --lang c`; [`generate_for`] with [`Backend::C`]).
pub fn generate_c(
    display_path: &str,
    text: &str,
    cas: &cas::Cas,
    float: Float,
) -> Result<(String, c::CFiles), Errors> {
    match generate_for(display_path, text, cas, Backend::C(float))? {
        Output::C(name, files) => Ok((name, files)),
        _ => unreachable!("the C backend prints C"),
    }
}

/// symbolica allows one thread at a time: concurrent loads (Python threads) wait here instead of aborting the process.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Loads a spec for evaluation without compiling ([`generate_for`] with [`Backend::Evaluator`]: the same stages, errors and warnings
/// as the Rust output). `display_path` names the spec in messages and in `ModelInfo::spec_path`; its file stem is the model's name.
pub fn load(display_path: &str, text: &str) -> Result<backend::program::Loaded, Errors> {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let cas = cas::Cas::acquire().map_err(|e| Errors(vec![plain(display_path, e)]))?;
    match generate_for(display_path, text, &cas, Backend::Evaluator)? {
        Output::Program(loaded) => Ok(loaded),
        _ => unreachable!("the evaluator backend builds a program"),
    }
}

/// What the symbolic stages and the analysis make of a spec, for every backend.
struct Derived {
    plant: mechanics::Plant,
    extension: Option<extend::Extension>,
    derivation: derive::Derivation,
    zero_dynamics: zero_dynamics::Analysis,
    /// Every non-fatal finding of the stages, in order.
    warnings: Vec<Diagnostic>,
}

/// The first two stages: the TOML structure ([`spec::read`]) and the validated model ([`model::build`]), named after the file stem; every spec error of both stages at once.
fn read_model(src: &SourceMap) -> Result<(spec::RawSpec, model::Model), Errors> {
    let stem = Path::new(&src.path)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("model")
        .to_string();
    let mut errs = vec![];
    if !ident::is_module_name(&stem) {
        errs.push(src.error(0, Problem::BadFileStem { stem: stem.clone() }));
    }
    let raw = spec::read(src, &mut errs);
    let model = raw
        .as_ref()
        .and_then(|r| model::build(&stem, src, r, &mut errs));
    match (raw, model) {
        (Some(raw), Some(model)) if errs.is_empty() => Ok((raw, model)),
        _ => Err(Errors(errs)),
    }
}

/// Runs the symbolic stages with a panic inside symbolica turned into an internal error, and a located failure into a diagnostic.
struct Stage<'a> {
    src: &'a SourceMap,
    cas: &'a cas::Cas,
}

impl Stage<'_> {
    /// The spec read and validated, its equations of motion, the extension it needs, the derivation and the zero dynamics.
    fn symbolic(&self) -> Result<Derived, Errors> {
        let (raw, model) = read_model(self.src)?;
        let cas = self.cas;
        cas.begin();
        let plant = self.derive("deriving the equations of motion", || {
            mechanics::equations(cas, model)
        })?;
        // A plant whose beta is singular everywhere (or a spec with [extension]) is extended first; the extended plant is an ordinary one.
        let split = self.derive("extending the plant", || derive::split(cas, &plant))?;
        let (plant, extension, ext_warnings) = self.derive("extending the plant", || {
            extend::apply(cas, plant, &raw, &split)
        })?;
        // The extended plant has dynamics of its own; the plant's split serves the derivation where there was no extension.
        let split = match extension {
            Some(_) => self.derive("deriving the laws", || derive::split(cas, &plant))?,
            None => split,
        };
        let derivation = self.derive("deriving the laws", || derive::derive(cas, &plant, split))?;
        // Numeric analysis of the derived laws (no symbolica), contained like the symbolic stages so a bug is an internal error.
        let (zero_dynamics, zd_warnings) =
            cas::contain(|| zero_dynamics::of_model(&plant, &derivation))
                .map_err(|e| self.internal("analysing the zero dynamics", e))?;
        let mut warnings = derivation.warnings.clone();
        warnings.extend(zd_warnings);
        warnings.extend(ext_warnings);
        Ok(Derived {
            plant,
            extension,
            derivation,
            zero_dynamics,
            warnings,
        })
    }

    fn internal(&self, during: &str, detail: String) -> Errors {
        Errors(vec![self
            .src
            .error(
                0,
                Problem::Internal {
                    during: during.to_string(),
                    detail,
                },
            )
            .with_note(
                "the spec was not accepted; please report this input",
            )])
    }

    fn derive<T>(
        &self,
        during: &str,
        f: impl FnOnce() -> Result<T, error::Failure>,
    ) -> Result<T, Errors> {
        self.cas
            .contain(f)
            .map_err(|e| self.internal(during, e))?
            .map_err(|f| {
                let budget = f.problem.code() == "work_budget";
                let mut diag = self.src.error(f.offset, f.problem);
                diag.notes = f.notes;
                if budget {
                    diag.notes.push(self.cas.budget_note(during));
                }
                Errors(vec![diag])
            })
    }

    /// Lowering, emission and rendering (no symbolica, but contained the same way, so a bug there is an internal error and not a crash): what `f` returns beside the text, and the formatted text.
    fn lower_and_emit<T>(
        &self,
        f: impl FnOnce() -> (T, Result<String, syn::Error>),
    ) -> Result<(T, String), Errors> {
        let (emitted, code) = cas::contain(f).map_err(|e| self.internal("emitting code", e))?;
        let code = code.map_err(|e| {
            self.internal(
                "formatting code",
                format!("generated code does not parse: {e}"),
            )
        })?;
        Ok((emitted, code))
    }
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

/// [`compile_dir`] with options, a selection of file names (all `*.toml` when empty) and the name of the file that includes every module.
pub(crate) fn compile_dir_with(
    models_dir: &Path,
    only: &[String],
    display_prefix: &str,
    out_dir: &Path,
    opts: &Options,
    include_file: &str,
) -> Result<CompileReport, Errors> {
    let files = selected_files(models_dir, only)?;
    let cas = cas::Cas::acquire()
        .map_err(|e| Errors(vec![plain(&models_dir.display().to_string(), e)]))?;
    let models = generate_files(&files, display_prefix, |d, t| {
        generate_with(d, t, &cas, opts)
    })?;
    write_all(&models, out_dir, include_file).map_err(|e| Errors(vec![io_diag(out_dir, &e)]))?;
    Ok(CompileReport {
        inputs: with_dir(models_dir, files),
        models,
    })
}

/// [`compile_dir_with`] for C: `NAME.h` and `NAME.c` per spec ([`generate_c`]), no include file; the report lists no Rust models.
pub(crate) fn compile_dir_c(
    models_dir: &Path,
    only: &[String],
    display_prefix: &str,
    out_dir: &Path,
    float: Float,
) -> Result<CompileReport, Errors> {
    let files = selected_files(models_dir, only)?;
    let cas = cas::Cas::acquire()
        .map_err(|e| Errors(vec![plain(&models_dir.display().to_string(), e)]))?;
    let made = generate_files(&files, display_prefix, |d, t| generate_c(d, t, &cas, float))?;
    write_c(&made, out_dir).map_err(|e| Errors(vec![io_diag(out_dir, &e)]))?;
    Ok(CompileReport {
        inputs: with_dir(models_dir, files),
        models: vec![],
    })
}

/// The folder, then every spec read (what `rerun-if-changed` needs).
fn with_dir(models_dir: &Path, mut files: Vec<PathBuf>) -> Vec<PathBuf> {
    files.insert(0, models_dir.to_path_buf());
    files
}

/// The specs of a folder, or the named ones (all `*.toml` when `only` is empty); a name that is not there is an error.
fn selected_files(models_dir: &Path, only: &[String]) -> Result<Vec<PathBuf>, Errors> {
    let mut files = spec_files(models_dir).map_err(|e| Errors(vec![io_diag(models_dir, &e)]))?;
    if !only.is_empty() {
        for name in only {
            if !files
                .iter()
                .any(|f| f.file_name().is_some_and(|n| n == name.as_str()))
            {
                return Err(Errors(vec![plain(
                    &models_dir.display().to_string(),
                    format!("no spec `{name}` in {}", models_dir.display()),
                )]));
            }
        }
        files.retain(|f| {
            f.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| only.iter().any(|o| o == n))
        });
    }
    Ok(files)
}

/// Generates each file with `gen(display path, text)`; every spec error of every file, or all results.
fn generate_files<T>(
    files: &[PathBuf],
    display_prefix: &str,
    gen: impl Fn(&str, &str) -> Result<T, Errors>,
) -> Result<Vec<T>, Errors> {
    let mut all_errs = vec![];
    let mut out = vec![];
    for f in files {
        let name = f.file_name().and_then(|s| s.to_str()).unwrap_or_default();
        let display = format!("{display_prefix}/{name}");
        match std::fs::read(f) {
            Ok(bytes) => match decode(&display, &bytes).and_then(|text| gen(&display, &text)) {
                Ok(g) => out.push(g),
                Err(e) => all_errs.extend(e.0),
            },
            Err(e) => all_errs.push(io_diag(f, &e)),
        }
    }
    if all_errs.is_empty() {
        Ok(out)
    } else {
        Err(Errors(all_errs))
    }
}

/// Writes `NAME.h` and `NAME.c` of each model, leaving unchanged files untouched.
pub(crate) fn write_c(models: &[(String, c::CFiles)], out_dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    for (name, f) in models {
        write_if_changed(&out_dir.join(format!("{name}.h")), &f.header)?;
        write_if_changed(&out_dir.join(format!("{name}.c")), &f.source)?;
    }
    Ok(())
}

/// The text of a spec file; bytes that are not UTF-8 are a spec error at the line and column where they start.
pub fn decode(display_path: &str, bytes: &[u8]) -> Result<String, Errors> {
    match std::str::from_utf8(bytes) {
        Ok(t) => Ok(t.to_string()),
        Err(e) => {
            let good = e.valid_up_to();
            // The valid prefix gives the line and column; the rest of the line is shown lossily.
            let lossy = String::from_utf8_lossy(bytes);
            let prefix = String::from_utf8_lossy(&bytes[..good]);
            let src = SourceMap::new(display_path, &lossy);
            Err(Errors(vec![src.error(
                prefix.len(),
                Problem::NotUtf8 { byte: bytes[good] },
            )]))
        }
    }
}

/// Writes each model's module and the file `include_file` that includes them all and lists the models; writes nothing if that file cannot be formatted.
pub fn write_all(models: &[Generated], out_dir: &Path, include_file: &str) -> std::io::Result<()> {
    let included = rust::render::include_file(models).map_err(|e| {
        std::io::Error::other(format!(
            "internal error: {include_file} does not parse: {e}"
        ))
    })?;
    std::fs::create_dir_all(out_dir)?;
    for g in models {
        write_if_changed(&out_dir.join(format!("{}.rs", g.name)), &g.code)?;
    }
    write_if_changed(&out_dir.join(include_file), &included)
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

/// A problem outside any spec (file system, lock, build environment), located at the path it concerns.
pub(crate) fn plain(path: &str, detail: String) -> Diagnostic {
    Diagnostic {
        loc: error::Loc {
            path: path.to_string(),
            line: 1,
            col: 1,
            line_text: String::new(),
        },
        problem: Problem::Environment { detail },
        notes: vec![],
        warning: false,
    }
}
