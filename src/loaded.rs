//! Plants loaded at run time (feature `generator`): a spec generated in this process into a feedlin-model
//! [`program`](feedlin_model::program), its blocks compiled to machine code at load time (feedlin-jit, Cranelift; the
//! interpreter where the host has no backend or `FEEDLIN_JIT=0`), behind the same [`Model`] interface as a compiled model, so every runtime
//! command (eval, verify, simulate, sweep, montecarlo, report) works on it unchanged.
//!
//! A loaded model lives until the process ends: [`Model::info`] hands out `&'static` descriptions, so each load leaks its model
//! (strings, tables, code: a few hundred kilobytes for the tri-rotor). Load a spec once, not once per evaluation.

use crate::{Args, Estimation, LawError, Model, ModelInfo};
use feedlin_model::program::Program;
use std::cell::RefCell;
use std::path::Path;
use std::sync::Mutex;

/// A model whose functions run as its program's native code (or on the instruction-list interpreter).
pub struct Loaded {
    info: &'static ModelInfo,
    program: Program<'static>,
    estimation: Option<&'static Estimation>,
    registers: usize,
}

thread_local! {
    /// Each thread's register file, grown to the largest program it ran: calls allocate nothing after a thread's first.
    static REGISTERS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

impl Loaded {
    /// The model's code.
    pub fn program(&self) -> &Program<'static> {
        &self.program
    }

    /// Index of a typed-only function of the compiled module (`b_beta`, `full_b_beta`, `act_b_beta`: b then beta, row-major).
    pub fn extra(&self, name: &str) -> Option<usize> {
        self.program.extra_index(name)
    }

    /// Evaluates function `k` of [`Loaded::extra`] into `out`.
    pub fn call_extra(&self, k: usize, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError> {
        REGISTERS.with(|r| {
            let mut r = r.borrow_mut();
            if r.len() < self.registers {
                r.resize(self.registers, 0.0);
            }
            self.program.call_extra(k, a, out, &mut r)
        })
    }
}

impl Model for Loaded {
    fn info(&self) -> &'static ModelInfo {
        self.info
    }

    fn call(&self, f: usize, a: &Args<'_>, out: &mut [f64]) -> Result<(), LawError> {
        REGISTERS.with(|r| {
            let mut r = r.borrow_mut();
            if r.len() < self.registers {
                r.resize(self.registers, 0.0);
            }
            self.program.call(f, a, out, &mut r)
        })
    }

    fn estimation(&self) -> Option<&'static Estimation> {
        self.estimation
    }
}

/// Why a spec could not be loaded.
#[derive(Debug)]
pub enum LoadError {
    /// The file could not be read.
    Io(String),
    /// The generator refused the spec: its diagnostics rendered as `feedlin-codegen check` prints them (`PATH:LINE:COL`).
    Spec(String),
    /// A setting in the environment it cannot use (`FEEDLIN_JIT` other than 0 or 1), named with its value.
    Environment(String),
}

impl std::fmt::Display for LoadError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LoadError::Io(m) | LoadError::Spec(m) | LoadError::Environment(m) => {
                f.write_str(m.trim_end())
            }
        }
    }
}

impl std::error::Error for LoadError {}

/// A loaded model and the generator's warnings about its spec (rendered; empty when none).
pub struct Load {
    pub model: &'static Loaded,
    pub warnings: String,
}

/// Spec paths of the models loaded so far, by the address of their info, so run records can name `--spec PATH` instead of a
/// model name that would select a compiled model.
static SPECS: Mutex<Vec<(usize, String)>> = Mutex::new(Vec::new());

/// Loads the spec file at `path` (named in messages and in the model's `spec_path` as given).
pub fn load(path: &Path) -> Result<Load, LoadError> {
    let display = path.display().to_string();
    let bytes =
        std::fs::read(path).map_err(|e| LoadError::Io(format!("cannot read {display}: {e}")))?;
    let text =
        feedlin_codegen::decode(&display, &bytes).map_err(|e| LoadError::Spec(e.to_string()))?;
    let l = load_text(&display, &text)?;
    SPECS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((l.model.info as *const ModelInfo as usize, display));
    Ok(l)
}

/// Loads spec text; `display_path` names it in messages, and its file stem is the model's name (`NAME.toml` for text of model NAME).
pub fn load_text(display_path: &str, text: &str) -> Result<Load, LoadError> {
    // Before generating: a mistyped setting is refused in milliseconds, not after the generator's seconds.
    let jit = jit_enabled()?;
    let l =
        feedlin_codegen::load(display_path, text).map_err(|e| LoadError::Spec(e.to_string()))?;
    let warnings = feedlin_codegen::error::Errors(l.warnings).to_string();
    let registers = l.program.registers();
    let model = Box::leak(Box::new(Loaded {
        info: l.info,
        program: if jit { native(l.program) } else { l.program },
        estimation: l.estimation,
        registers,
    }));
    Ok(Load { model, warnings })
}

/// Whether loaded models get native code: yes unless the environment sets `FEEDLIN_JIT=0` (the interpreter, for comparisons);
/// `FEEDLIN_JIT=1` or unset is the JIT, anything else is refused (a `FEEDLIN_JIT=off` meant as "off" must not silently mean on).
pub fn jit_enabled() -> Result<bool, LoadError> {
    match std::env::var_os("FEEDLIN_JIT") {
        None => Ok(true),
        Some(v) if v == "1" => Ok(true),
        Some(v) if v == "0" => Ok(false),
        Some(v) => Err(LoadError::Environment(format!(
            "FEEDLIN_JIT={}: expected 0 (the interpreter) or 1 (native code, the default)",
            v.to_string_lossy()
        ))),
    }
}

/// `program` with its blocks compiled to machine code (feedlin-jit), or unchanged where the host has no Cranelift backend: the
/// interpreter computes the same bits, only slower, so a load never fails for the JIT.
fn native(program: Program<'static>) -> Program<'static> {
    let compiled = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        feedlin_jit::compile(&program)
    }));
    match compiled {
        Ok(Ok(c)) => {
            // Leaked like the rest of the model: the code stays mapped for the process's lifetime.
            let c = Box::leak(Box::new(c));
            // SAFETY: feedlin-jit compiled each function from its block, the same operations on the same registers and
            // argument entries (checked in range by `Program::new`), and storing only the block's results; the leaked module
            // keeps the code mapped for 'static.
            unsafe { program.with_native(&c.native) }
        }
        _ => program,
    }
}

/// The spec file a model was loaded from by [`load`] (None for compiled models and for text loaded with [`load_text`]).
pub fn spec_path(model: &dyn Model) -> Option<String> {
    let key = model.info() as *const ModelInfo as usize;
    SPECS
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, p)| p.clone())
}
