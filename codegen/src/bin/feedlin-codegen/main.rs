//! Command-line front end of the generator: `check`, `emit`, `report`, `new` and `completions` (DESIGN.md sections 4 and 4b).
//!
//! Exit status: 0 success, 1 a spec error (or a file that cannot be read or written), 2 a usage error (clap's own, and semantic ones such as an invalid model name for `new`).
//! Machine output (`--json`) goes to stdout as one JSON document; messages go to stderr.

mod new;

use clap::{Args, CommandFactory, Parser, Subcommand};
use feedlin_codegen::{
    error::Errors, generate_with, symbolic::cas::Cas, write_all, Float, Generated, Options,
};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "feedlin-codegen",
    version,
    about = "Turn plant specs (TOML) into verified feedback-linearising control laws (Rust)",
    after_help = "Examples:\n  feedlin-codegen check models/*.toml\n  feedlin-codegen emit models/trirotor.toml --out-dir out/\n  feedlin-codegen report models/trirotor.toml --json\n  feedlin-codegen new my_plant --mimo\n  feedlin-codegen completions bash > feedlin-codegen.bash\n\nExit status: 0 success, 1 spec error, 2 usage error."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate specs: every error with its PATH:LINE:COL location
    #[command(
        after_help = "Examples:\n  feedlin-codegen check models/*.toml\n  feedlin-codegen check models/trirotor.toml --json"
    )]
    Check(CheckArgs),
    /// Write the generated Rust of each spec (the same text build.rs produces), plus feedlin_models.rs (one module per spec and the list of models)
    #[command(
        after_help = "Examples:\n  feedlin-codegen emit models/trirotor.toml --out-dir out/\n  feedlin-codegen emit models/*.toml --out-dir generated-src/"
    )]
    Emit(EmitArgs),
    /// Relative degrees, zero dynamics, factored det beta, singular sets and operation counts of one spec
    #[command(
        after_help = "Examples:\n  feedlin-codegen report models/trirotor.toml\n  feedlin-codegen report models/maglev.toml --json"
    )]
    Report(ReportArgs),
    /// Write a commented template spec that builds as it is
    #[command(
        after_help = "Examples:\n  feedlin-codegen new my_pendulum            # models/my_pendulum.toml, single input and output\n  feedlin-codegen new planar_mass --mimo\n  feedlin-codegen new motor_arm --actuators --dir specs/"
    )]
    New(new::NewArgs),
    /// Print a shell completion script on stdout
    #[command(
        after_help = "Examples:\n  feedlin-codegen completions bash > ~/.local/share/bash-completion/completions/feedlin-codegen\n  feedlin-codegen completions zsh > ~/.zfunc/_feedlin-codegen"
    )]
    Completions {
        /// The shell to generate completions for
        shell: clap_complete::Shell,
    },
}

#[derive(Args)]
struct CheckArgs {
    /// Spec files (TOML)
    #[arg(required = true, value_name = "SPEC")]
    specs: Vec<PathBuf>,
    /// Print one JSON document on stdout: per spec its model name and relative degrees, and every diagnostic
    #[arg(long)]
    json: bool,
}

/// Options of `emit`; new switches of the emitted code belong here (its run function reads only this struct).
#[derive(Args)]
struct EmitArgs {
    /// Spec files (TOML)
    #[arg(required = true, value_name = "SPEC")]
    specs: Vec<PathBuf>,
    /// Folder to write NAME.rs and feedlin_models.rs into (created if missing)
    #[arg(long, value_name = "DIR", value_parser = non_empty_path)]
    out_dir: PathBuf,
    /// Everything the laws need inside each file (error type, guarded solve): builds in a crate whose only dependency is nalgebra
    #[arg(long)]
    standalone: bool,
    /// Only core and the libm crate (for #![no_std] firmware; nalgebra with default-features = false and its libm feature)
    #[arg(long)]
    no_std: bool,
    /// Float type of the laws (f32 output is standalone)
    #[arg(long, value_enum, default_value_t = FloatArg::F64)]
    float: FloatArg,
    /// Output language: Rust (NAME.rs and feedlin_models.rs), or C99 (NAME.h and NAME.c, only <math.h> and <stdint.h>)
    #[arg(long, value_enum, default_value_t = LangArg::Rust)]
    lang: LangArg,
}

/// `--lang` values.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LangArg {
    Rust,
    C,
}

/// `--float` values.
#[derive(Clone, Copy, clap::ValueEnum)]
enum FloatArg {
    F64,
    F32,
}

impl EmitArgs {
    fn options(&self) -> Options {
        Options {
            float: match self.float {
                FloatArg::F64 => Float::F64,
                FloatArg::F32 => Float::F32,
            },
            standalone: self.standalone,
            no_std: self.no_std,
            serde: None,
        }
    }
}

#[derive(Args)]
struct ReportArgs {
    /// Spec file (TOML)
    #[arg(value_name = "SPEC")]
    spec: PathBuf,
    /// Print the report as one JSON document on stdout
    #[arg(long)]
    json: bool,
}

/// A path flag that is not empty: `--out-dir ""` would silently mean the current folder.
fn non_empty_path(s: &str) -> Result<PathBuf, String> {
    if s.is_empty() {
        Err("the folder must not be empty (use `.` for the current folder)".into())
    } else {
        Ok(PathBuf::from(s))
    }
}

/// How a command failed after its arguments were accepted.
enum Failure {
    /// Spec errors or I/O: exit 1; the message has been printed already when empty.
    Failed(String),
    /// A semantic usage error: exit 2 with clap's formatting.
    Usage(clap::Error),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version are "errors" with exit code 0 that print to stdout.
            let _ = e.print();
            return ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    };
    let result = match cli.command {
        Command::Check(a) => check(&a),
        Command::Emit(a) => emit(&a),
        Command::Report(a) => report(&a),
        Command::New(a) => new::run(&a).map_err(|e| match e {
            new::NewError::Usage(msg) => Failure::Usage(usage_error("new", msg)),
            new::NewError::Io(msg) => Failure::Failed(msg),
        }),
        Command::Completions { shell } => {
            let mut cmd = Cli::command();
            clap_complete::generate(shell, &mut cmd, "feedlin-codegen", &mut std::io::stdout());
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Failed(msg)) => {
            if !msg.is_empty() {
                eprintln!("error: {msg}");
            }
            ExitCode::FAILURE
        }
        Err(Failure::Usage(e)) => {
            let _ = e.print();
            ExitCode::from(2)
        }
    }
}

/// A usage error formatted by clap with the usage line of subcommand `sub`.
fn usage_error(sub: &str, msg: String) -> clap::Error {
    let mut cmd = Cli::command();
    cmd.build();
    match cmd.find_subcommand_mut(sub) {
        Some(s) => s.error(clap::error::ErrorKind::ValueValidation, msg),
        None => cmd.error(clap::error::ErrorKind::ValueValidation, msg),
    }
}

/// Generates every spec; on any error prints nothing to stdout here and returns the collected diagnostics.
fn generate_all(
    specs: &[PathBuf],
    cas: &Cas,
    opts: &Options,
) -> Result<(Vec<Generated>, Errors), Failure> {
    let mut models = vec![];
    let mut errors = Errors::default();
    for s in specs {
        let display = s.display().to_string();
        let bytes =
            std::fs::read(s).map_err(|e| Failure::Failed(format!("cannot read {display}: {e}")))?;
        match feedlin_codegen::decode(&display, &bytes)
            .and_then(|text| generate_with(&display, &text, cas, opts))
        {
            Ok(g) => {
                errors.0.extend(g.warnings.iter().cloned());
                models.push(g)
            }
            Err(e) => errors.0.extend(e.0),
        }
    }
    Ok((models, errors))
}

fn diagnostics_json(errors: &Errors) -> serde_json::Value {
    errors
        .0
        .iter()
        .map(|d| {
            json!({
                "severity": if d.warning { "warning" } else { "error" },
                "kind": d.problem.code(),
                "message": d.message(),
                "path": d.loc.path,
                "line": d.loc.line,
                "col": d.loc.col,
                "notes": d.notes,
            })
        })
        .collect()
}

fn check(a: &CheckArgs) -> Result<(), Failure> {
    let cas = start_symbolica().map_err(Failure::Failed)?;
    let (models, errors) = generate_all(&a.specs, &cas, &Options::default())?;
    eprint!("{errors}");
    if a.json {
        let specs: Vec<_> = models
            .iter()
            .map(|g| {
                json!({
                    "model": g.name,
                    "relative_degrees": g.report.plant.relative_degrees,
                    "full_relative_degrees": g.report.full.as_ref().map(|f| &f.relative_degrees),
                })
            })
            .collect();
        let doc = json!({"ok": !errors.has_errors(), "models": specs, "diagnostics": diagnostics_json(&errors)});
        println!("{doc}");
    } else {
        for g in &models {
            eprintln!(
                "ok: {} (relative degrees {:?})",
                g.name, g.report.plant.relative_degrees
            );
        }
    }
    if errors.has_errors() {
        Err(Failure::Failed(String::new()))
    } else {
        Ok(())
    }
}

fn emit(a: &EmitArgs) -> Result<(), Failure> {
    if a.lang == LangArg::C {
        return emit_c(a);
    }
    let cas = start_symbolica().map_err(Failure::Failed)?;
    let (models, errors) = generate_all(&a.specs, &cas, &a.options())?;
    eprint!("{errors}");
    if errors.has_errors() {
        return Err(Failure::Failed(String::new()));
    }
    write_all(&models, &a.out_dir, "feedlin_models.rs")
        .map_err(|e| Failure::Failed(format!("cannot write into {}: {e}", a.out_dir.display())))?;
    let mut names: Vec<&str> = models.iter().map(|g| g.name.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    for n in names {
        eprintln!("wrote {}", a.out_dir.join(format!("{n}.rs")).display());
    }
    Ok(())
}

/// `emit --lang c`: NAME.h and NAME.c per spec, nothing written unless every spec generates.
fn emit_c(a: &EmitArgs) -> Result<(), Failure> {
    let cas = start_symbolica().map_err(Failure::Failed)?;
    let mut files = vec![];
    let mut failed = false;
    for spec in &a.specs {
        let text = std::fs::read_to_string(spec)
            .map_err(|e| Failure::Failed(format!("cannot read {}: {e}", spec.display())))?;
        match feedlin_codegen::generate_c(
            &spec.display().to_string(),
            &text,
            &cas,
            a.options().float,
        ) {
            Ok(f) => files.push(f),
            Err(e) => {
                eprint!("{e}");
                failed = true;
            }
        }
    }
    if failed {
        return Err(Failure::Failed(String::new()));
    }
    std::fs::create_dir_all(&a.out_dir)
        .map_err(|e| Failure::Failed(format!("cannot create {}: {e}", a.out_dir.display())))?;
    for (name, f) in files {
        for (ext, text) in [("h", &f.header), ("c", &f.source)] {
            let path = a.out_dir.join(format!("{name}.{ext}"));
            std::fs::write(&path, text)
                .map_err(|e| Failure::Failed(format!("cannot write {}: {e}", path.display())))?;
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}

fn report(a: &ReportArgs) -> Result<(), Failure> {
    let cas = start_symbolica().map_err(Failure::Failed)?;
    let (models, errors) = generate_all(std::slice::from_ref(&a.spec), &cas, &Options::default())?;
    eprint!("{errors}");
    if errors.has_errors() {
        return Err(Failure::Failed(String::new()));
    }
    let r = &models[0].report;
    if a.json {
        println!("{}", r.json());
    } else {
        print!("{}", r.text());
    }
    Ok(())
}

/// Takes the symbolica lock and starts symbolica with stdout pointed at stderr.
/// Unlicensed symbolica prints its restricted-mode notice on stdout when it starts; on stderr the user still sees it, and stdout carries only this command's output (the JSON of `--json`).
fn start_symbolica() -> Result<Cas, String> {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    // SAFETY: dup/dup2/close on the process's own standard descriptors; no Rust object owns fd 1 exclusively, and it is restored below.
    let saved = unsafe { libc::dup(1) };
    if saved >= 0 {
        unsafe { libc::dup2(2, 1) };
    }
    let cas = Cas::acquire().and_then(|c| {
        c.atom(&feedlin_codegen::expr::Expr::int(1))
            .map(|_| c)
            .map_err(|e| e.to_string())
    });
    let _ = std::io::stdout().flush();
    if saved >= 0 {
        unsafe {
            libc::dup2(saved, 1);
            libc::close(saved);
        }
    }
    cas
}
