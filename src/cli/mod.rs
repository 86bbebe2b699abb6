//! The `feedlin` command line for any list of models: `models`, `eval`, `report`, `verify`, `simulate`, `sweep`, `completions` (DESIGN.md sections 4 and 4b).
//!
//! `feedlin`'s own binary is `fn main() -> ExitCode { feedlin::cli::main(feedlin::MODELS) }`; a downstream crate calls the same function with its own models
//! and gets the same commands, flags, JSON and exit codes, under its own program name.
//!
//! Conventions (cargo, ripgrep and uv do the same): stdout carries the command's result (a table, or one JSON document with `--json`),
//! stderr carries messages and progress. Exit status 0 success, 1 the command ran and found a failure (verification failed, a file could not be read or written),
//! 2 a usage error (clap's own, and semantic ones such as an unknown model or a run that would not fit in memory). A diverged or singular simulation is a result: exit 0.

mod eval;
mod models;
mod montecarlo;
mod record;
mod report;
mod simulate;
mod staging;
mod sweep;
/// The command line's value parsers and numeric ranges (public: the Python package refuses the same ranges).
pub mod values;
mod verify;

/// The limits `simulate` refuses runs beyond (also applied by the Python package's `Model.simulate`).
pub use simulate::{MAX_SAMPLES, MAX_STEPS};

use crate::Model;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::process::ExitCode;

/// Models the CLI was started with.
pub type Models = &'static [&'static dyn Model];

#[derive(Parser)]
#[command(
    version,
    about = "Verified feedback-linearising control laws: evaluate, verify against finite differences, simulate the paper's four cases, sweep"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the compiled-in models, one per line
    Models(models::ModelsArgs),
    /// Evaluate b, beta, det beta, T, alpha, the singularity margin and, given v, the law (and the full system's likewise, with N, C1, C2) at a point, as one JSON object
    Eval(eval::EvalArgs),
    /// The generator's report of a model (relative degrees, zero dynamics, determinants, singular sets, operation counts), embedded at build time
    Report(report::ReportArgs),
    /// Check every generated function against central finite differences at random states (exit 1 on any failure)
    Verify(verify::VerifyArgs),
    /// Simulate one of the paper's cases (1-4), or all of them: CSV, figure, summary.json and a one-line JSON summary
    Simulate(simulate::SimulateArgs),
    /// Stability sweeps over actuator lags, outer bandwidth and inner gain, on all cores: CSVs, heat maps and summary.json
    Sweep(sweep::SweepArgs),
    /// Monte Carlo campaign of one case with dispersed parameters and initial states, on all cores, shardable: runs.csv, summary.json (success probability, Wilson 95 % interval, quantiles, worst runs), figures
    Montecarlo(montecarlo::MontecarloArgs),
    /// Combine the output folders of the shards of a campaign into the files one unsharded `montecarlo` run writes
    MontecarloMerge(montecarlo::MergeArgs),
    /// Print a shell completion script on stdout
    Completions {
        /// The shell to generate completions for
        shell: clap_complete::Shell,
    },
}

/// How a command that parsed failed.
#[derive(Debug)]
pub(crate) enum CliError {
    /// A semantic usage error (exit 2): one-line reason; clap adds the usage line and the `--help` hint.
    Usage(String),
    /// The command ran and found a failure, or could not read or write a file (exit 1).
    Failed(String),
    /// Failure already reported on stdout/stderr (exit 1).
    Reported,
    /// A usage error already reported on stderr (exit 2): a spec given with `--spec` that the generator refused.
    UsageReported,
}

/// The program's name as the user invoked it (the file stem of argv[0]), so a downstream binary shows its own name.
fn program_name(arg0: Option<&std::ffi::OsString>) -> String {
    arg0.and_then(|a| {
        std::path::Path::new(a)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
    })
    .filter(|s| !s.is_empty())
    .unwrap_or_else(|| "feedlin".into())
}

/// The clap command for `models`: program name, model names as the possible values of MODEL (so completions and errors list them), examples naming the first model.
/// The run options' defaults depend on the model being run (its `[scenario]`), so they are stated in each flag's help, not given to clap.
fn command(name: &str, models: Models) -> clap::Command {
    let names: Vec<&'static str> = models.iter().map(|m| m.info().name).collect();
    let example = names.first().copied().unwrap_or("MODEL");
    let model_values = || {
        clap::builder::PossibleValuesParser::new(
            names.iter().map(|n| clap::builder::PossibleValue::new(*n)),
        )
    };
    let mut cmd = Cli::command()
        .name(name.to_string())
        .bin_name(name.to_string())
        .after_help(format!(
            "Examples:\n  {name} models\n  {name} verify\n  {name} simulate {example} --case 3 --out-dir out/\n  {name} completions bash > {name}.bash\n\nExit status: 0 success (a diverged simulation is a result), 1 failure found, 2 usage error."
        ));
    for (sub, examples) in examples(name, example) {
        cmd = cmd.mut_subcommand(sub, |c| {
            let c = c.after_help(examples);
            if c.get_arguments().any(|a| a.get_id() == "model") {
                c.mut_arg("model", |a| a.value_parser(model_values()))
            } else {
                c
            }
        });
    }
    cmd
}

/// `--help` examples per subcommand.
fn examples(name: &str, m: &str) -> Vec<(&'static str, String)> {
    vec![
        ("models", format!("Examples:\n  {name} models\n  {name} models --json")),
        ("eval", format!("Examples:\n  {name} eval {m} --at point.json\n\nPOINT.json: {{\"states\": {{...}} or [...], \"actuator_states\": {{...}} or [...], \"parameters\": {{...}}, \"v\": [...], \"v_full\": [...]}}, by name or in spec order; parameters default to the spec's values;\nv (one per output) adds the plant law's u under \"plant\", v_full the classical full law's under \"full\".")),
        ("verify", format!("Examples:\n  {name} verify\n  {name} verify {m} --json")),
        ("report", format!("Examples:\n  {name} report {m}\n  {name} report {m} --json")),
        ("simulate", format!("Examples:\n  {name} simulate {m} --case 3 --out-dir out/\n  {name} simulate {m} --all --out-dir out/ --format png\n  {name} simulate {m} --case 1 --t-end 5 --param NAME=VALUE --out-dir out/\n\nWrites CASE.csv, CASE.svg (or .png), CASE.json and summary.json (the run record: configuration and summary) into the folder;\nthe last stdout line is the one-line JSON summary. `command` in summary.json repeats the run.")),
        ("sweep", format!("Examples:\n  {name} sweep {m} --out-dir out/\n  {name} sweep {m} --out-dir out/ --t-end 10 --json")),
        ("montecarlo", format!("Examples:\n  {name} montecarlo {m} --case 3 --runs 1000 --seed 1 --out-dir mc/\n  {name} montecarlo {m} --case 3 --runs 10000 --shard 0/4 --out-dir mc/shard0\n  {name} montecarlo {m} --case 1 --runs 200 --disperse-params 10 --out-dir mc/\n\nSuccess: {}.\nRun i draws from a generator seeded by (seed, i) only: the same whatever --threads and --shard.\nWrites runs.csv, summary.json, run-NNNNNN.json (the worst runs; replay one with `cd DIR && {name} simulate ... --replay run-NNNNNN.json`), histogram.svg and scatter.svg.", crate::sim::montecarlo::SUCCESS_CRITERION)),
        ("montecarlo-merge", format!("Examples:\n  {name} montecarlo-merge mc/shard0 mc/shard1 mc/shard2 mc/shard3 --out-dir mc/all\n\nThe merged folder holds the files one unsharded run of the same campaign writes, byte for byte.")),
        ("completions", format!("Examples:\n  {name} completions bash > ~/.local/share/bash-completion/completions/{name}\n  {name} completions zsh > ~/.zfunc/_{name}\n  {name} completions fish > ~/.config/fish/completions/{name}.fish")),
    ]
}

/// Runs the command line over `models` and returns the exit status (0 success, 1 failure found, 2 usage error).
pub fn main(models: Models) -> ExitCode {
    run(models, std::env::args_os())
}

/// [`main`] with explicit arguments (the first is the program name), for tests and embedding.
pub fn run<I, T>(models: Models, args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let args: Vec<std::ffi::OsString> = args.into_iter().map(Into::into).collect();
    let name = program_name(args.first());
    let mut cmd = command(&name, models);
    let parsed = cmd
        .try_get_matches_from_mut(args)
        .and_then(|m| Cli::from_arg_matches(&m));
    let cli = match parsed {
        Ok(c) => c,
        Err(e) => {
            // --help and --version arrive here too, with exit code 0 and text for stdout.
            let code = e.exit_code().clamp(0, 255) as u8;
            let e = e.format(&mut cmd);
            let plain = e.render().to_string();
            if e.use_stderr() && has_long_number(&plain) {
                // clap repeats the value as typed: a 301-digit number is cut here, as every message of ours cuts it.
                eprint!("{}", cut_long_numbers(&plain));
            } else {
                let _ = e.print();
            }
            return ExitCode::from(code);
        }
    };
    let (sub, result) = match cli.command {
        Command::Models(a) => ("models", models::run(models, &a)),
        Command::Eval(a) => ("eval", eval::run(models, &a)),
        Command::Verify(a) => ("verify", verify::run(models, &a)),
        Command::Report(a) => ("report", report::run(models, &a)),
        Command::Simulate(a) => ("simulate", simulate::run(models, &name, &a)),
        Command::Sweep(a) => ("sweep", sweep::run(models, &name, &a)),
        Command::Montecarlo(a) => ("montecarlo", montecarlo::run(models, &name, &a)),
        Command::MontecarloMerge(a) => ("montecarlo-merge", montecarlo::merge(models, &name, &a)),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut cmd, name.clone(), &mut std::io::stdout());
            ("completions", Ok(()))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError::Usage(msg)) => {
            cmd.build();
            let e = match cmd.find_subcommand_mut(sub) {
                Some(s) => s.error(clap::error::ErrorKind::ValueValidation, msg),
                None => cmd.error(clap::error::ErrorKind::ValueValidation, msg),
            };
            let _ = e.print();
            ExitCode::from(2)
        }
        Err(CliError::Failed(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::FAILURE
        }
        Err(CliError::Reported) => ExitCode::FAILURE,
        Err(CliError::UsageReported) => ExitCode::from(2),
    }
}

/// Longest run of digits a message shows whole.
const LONG_NUMBER: usize = 20;

fn has_long_number(s: &str) -> bool {
    s.split(|c: char| !c.is_ascii_digit())
        .any(|d| d.len() >= LONG_NUMBER)
}

/// Replaces each run of 20 digits or more by its first 6 and its length.
fn cut_long_numbers(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut digits = String::new();
    let flush = |d: &mut String, out: &mut String| {
        if d.len() >= LONG_NUMBER {
            out.push_str(&format!("{}...({} digits)", &d[..6], d.len()));
        } else {
            out.push_str(d);
        }
        d.clear();
    };
    for c in s.chars() {
        if c.is_ascii_digit() {
            digits.push(c);
        } else {
            flush(&mut digits, &mut out);
            out.push(c);
        }
    }
    flush(&mut digits, &mut out);
    out
}

/// Parses `argv` (program name, `montecarlo`, then its flags) as the command line does: for `montecarlo-merge`, which re-reads a campaign's flags from its summary.
pub(crate) fn parse_montecarlo(
    models: Models,
    program: &str,
    argv: &[String],
) -> Result<montecarlo::MontecarloArgs, String> {
    let mut cmd = command(program, models);
    let m = cmd
        .try_get_matches_from_mut(argv)
        .map_err(|e| e.to_string())?;
    match Cli::from_arg_matches(&m)
        .map_err(|e| e.to_string())?
        .command
    {
        Command::Montecarlo(a) => Ok(a),
        _ => Err("not a montecarlo command".into()),
    }
}

/// The model a command runs: a compiled one by name, or the spec of `--spec` loaded now (clap has checked that exactly one is given).
pub(crate) fn target(
    models: Models,
    name: Option<&str>,
    spec: Option<&std::path::Path>,
) -> Result<&'static dyn Model, CliError> {
    match (name, spec) {
        (_, Some(p)) => load_spec(p),
        (Some(n), None) => find(models, n),
        (None, None) => Err(CliError::Usage("give a MODEL or --spec PATH.toml".into())),
    }
}

/// Generates and loads a spec, printing the generator's diagnostics on stderr as `feedlin-codegen check` does.
#[cfg(feature = "generator")]
fn load_spec(p: &std::path::Path) -> Result<&'static dyn Model, CliError> {
    match crate::loaded::load(p) {
        Ok(l) => {
            eprint!("{}", l.warnings);
            Ok(l.model)
        }
        Err(crate::loaded::LoadError::Spec(msg)) => {
            eprint!("{msg}");
            Err(CliError::UsageReported)
        }
        Err(crate::loaded::LoadError::Io(msg)) => Err(CliError::Usage(format!("--spec: {msg}"))),
        Err(crate::loaded::LoadError::Environment(msg)) => Err(CliError::Usage(msg)),
    }
}

#[cfg(not(feature = "generator"))]
fn load_spec(p: &std::path::Path) -> Result<&'static dyn Model, CliError> {
    Err(CliError::Usage(format!(
        "--spec {}: this build has no generator (feedlin's `generator` feature); compile the model in instead (feedlin-codegen emit, or models/)",
        p.display()
    )))
}

/// Finds a model by name (clap has already checked it is one of them).
pub(crate) fn find(models: Models, name: &str) -> Result<&'static dyn Model, CliError> {
    models
        .iter()
        .copied()
        .find(|m| m.info().name == name)
        .ok_or_else(|| {
            let known: Vec<&str> = models.iter().map(|m| m.info().name).collect();
            CliError::Usage(format!(
                "unknown model `{name}` (models: {})",
                known.join(", ")
            ))
        })
}
