//! The build-script API, in the manner of prost-build: a [`Builder`] naming a folder of specs, the output folder and the kind of code,
//! whose [`Builder::compile`] generates every spec and tells Cargo what it read.

use crate::backend::rust::{Float, Options};
use crate::error::Errors;
use crate::CompileReport;
use std::path::{Path, PathBuf};

/// Generates the laws of a folder of specs, typically from `build.rs`.
///
/// ```no_run
/// // build.rs: generates models/*.toml into OUT_DIR/feedlin_models.rs
/// fn main() {
///     if let Err(e) = feedlin_codegen::Builder::new().compile() {
///         eprintln!("{e}");
///         std::process::exit(1);
///     }
/// }
/// ```
/// Then, in the crate, `feedlin_model::include_models!();` gives one module per spec and `MODELS`.
#[derive(Clone, Debug)]
pub struct Builder {
    specs_dir: PathBuf,
    files: Vec<String>,
    display_prefix: Option<String>,
    out_dir: Option<PathBuf>,
    include_file: String,
    options: Options,
    cargo_metadata: bool,
    lang: Lang,
}

/// The language [`Builder::compile`] writes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Lang {
    /// `NAME.rs` per spec and the include file (the default).
    #[default]
    Rust,
    /// `NAME.h` and `NAME.c` per spec (C99, `<math.h>` and `<stdint.h>` only), for a CMake or Make project to take; no include file.
    C,
}

impl Default for Builder {
    fn default() -> Self {
        Builder {
            specs_dir: PathBuf::from("models"),
            files: vec![],
            display_prefix: None,
            out_dir: None,
            include_file: "feedlin_models.rs".into(),
            options: Options::default(),
            cargo_metadata: true,
            lang: Lang::Rust,
        }
    }
}

impl Builder {
    /// Specs from `models/`, output into `OUT_DIR`, f64 laws implementing `feedlin_model::Model`.
    pub fn new() -> Self {
        Self::default()
    }

    /// The folder of `*.toml` specs (relative paths are relative to the build script's working directory, the package root).
    pub fn specs_dir(mut self, dir: impl AsRef<Path>) -> Self {
        self.specs_dir = dir.as_ref().to_path_buf();
        self
    }

    /// Generate only this spec of the folder (a file name such as `trirotor.toml`; call again for more). Default: every `*.toml` of the folder.
    pub fn file(mut self, name: impl Into<String>) -> Self {
        self.files.push(name.into());
        self
    }

    /// How the specs folder is named in messages and generated comments (default: the folder as given). Keep it relative: generated files hold no absolute paths.
    pub fn display_prefix(mut self, prefix: impl Into<String>) -> Self {
        self.display_prefix = Some(prefix.into());
        self
    }

    /// Where to write (default: `OUT_DIR`).
    pub fn out_dir(mut self, dir: impl AsRef<Path>) -> Self {
        self.out_dir = Some(dir.as_ref().to_path_buf());
        self
    }

    /// Name of the file that includes every module (default `feedlin_models.rs`, what `feedlin_model::include_models!()` includes).
    pub fn include_file(mut self, name: impl Into<String>) -> Self {
        self.include_file = name.into();
        self
    }

    /// The float type of the laws; f32 output is standalone.
    pub fn float(mut self, float: Float) -> Self {
        self.options.float = float;
        self
    }

    /// Standalone output: everything the laws need inside each file, for a crate whose only dependency is nalgebra (no `Model` table).
    pub fn standalone(mut self, on: bool) -> Self {
        self.options.standalone = on;
        self
    }

    /// `no_std` output: only `core` and the `libm` crate for elementary functions.
    pub fn no_std(mut self, on: bool) -> Self {
        self.options.no_std = on;
        self
    }

    /// Derive serde's Serialize and Deserialize on every `Params`, behind `cfg_attr(feature = FEATURE)`, or always with `""`.
    pub fn serde(mut self, feature: impl Into<String>) -> Self {
        self.options.serde = Some(feature.into());
        self
    }

    /// Print `cargo:rerun-if-changed` for the folder and every spec and `cargo:warning=` for each warning (default on).
    pub fn cargo_metadata(mut self, on: bool) -> Self {
        self.cargo_metadata = on;
        self
    }

    /// The output language (default Rust); with [`Lang::C`], the `float` option chooses `double` or `float`, the others do not apply.
    pub fn lang(mut self, lang: Lang) -> Self {
        self.lang = lang;
        self
    }

    /// Generates every spec of the folder; writes nothing unless all succeed. The error's `Display` is the rendered, located messages.
    pub fn compile(&self) -> Result<CompileReport, Errors> {
        let out = match &self.out_dir {
            Some(d) => d.clone(),
            None => std::env::var_os("OUT_DIR")
                .map(PathBuf::from)
                .ok_or_else(|| {
                    Errors(vec![crate::plain(
                        "OUT_DIR",
                        "OUT_DIR is not set: call Builder::out_dir outside a build script".into(),
                    )])
                })?,
        };
        let prefix = self.display_prefix.clone().unwrap_or_else(|| {
            self.specs_dir
                .to_string_lossy()
                .trim_end_matches('/')
                .to_string()
        });
        if self.cargo_metadata {
            // Once a build script prints one rerun-if-changed, Cargo watches only what it names: the folder (new specs) and every spec.
            println!("cargo:rerun-if-changed={}", self.specs_dir.display());
            println!("cargo:rerun-if-env-changed=FEEDLIN_LOCK_DIR");
        }
        let result = match self.lang {
            Lang::Rust => crate::compile_dir_with(
                &self.specs_dir,
                &self.files,
                &prefix,
                &out,
                &self.options,
                &self.include_file,
            ),
            Lang::C => crate::compile_dir_c(
                &self.specs_dir,
                &self.files,
                &prefix,
                &out,
                self.options.float,
            ),
        };
        if self.cargo_metadata {
            if let Ok(report) = &result {
                for f in &report.inputs {
                    println!("cargo:rerun-if-changed={}", f.display());
                }
                for w in report.models.iter().flat_map(|g| &g.warnings) {
                    for line in w.to_string().lines() {
                        println!("cargo:warning={line}");
                    }
                }
            }
        }
        result
    }
}
