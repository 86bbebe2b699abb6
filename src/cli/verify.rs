//! `feedlin verify [MODEL]`: every generated function against finite differences (DESIGN.md section 6, level 1), as a table or JSON; exit 1 on any failure.

use super::{find, CliError, Models};
use crate::verify::{verify, TOLERANCE};
use serde_json::json;

/// Random states per model, and the seed that makes them reproducible.
const SAMPLES: usize = 20;
const SEED: u64 = 0xFEED;

#[derive(clap::Args)]
pub struct VerifyArgs {
    /// Only this model (default: all)
    #[arg(value_name = "MODEL")]
    model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    spec: Option<std::path::PathBuf>,
    /// Print one JSON document on stdout: every function's worst relative error and whether it passed
    #[arg(long)]
    json: bool,
}

pub fn run(models: Models, a: &VerifyArgs) -> Result<(), CliError> {
    let selected: Vec<_> = match (&a.model, &a.spec) {
        (_, Some(p)) => vec![super::target(models, None, Some(p))?],
        (Some(n), None) => vec![find(models, n)?],
        (None, None) => models.to_vec(),
    };
    let mut failed = false;
    let mut rows = vec![];
    if !a.json {
        println!(
            "{:<16} {:<24} {:>7} {:>12}  against",
            "model", "function", "checks", "worst rel"
        );
    }
    for m in selected {
        let name = m.info().name;
        for r in verify(m, SAMPLES, SEED).map_err(|e| CliError::Failed(format!("{name}: {e}")))? {
            failed |= !r.passed();
            if a.json {
                rows.push(json!({
                    "model": name,
                    "function": r.function,
                    "against": r.against,
                    "checks": r.checks,
                    // JSON has no infinity: a NaN or infinite error is recorded as null and fails.
                    "worst_relative_error": if r.worst.is_finite() { json!(r.worst) } else { json!(null) },
                    "passed": r.passed(),
                }));
            } else {
                println!(
                    "{:<16} {:<24} {:>7} {:>12.3e}  {}{}",
                    name,
                    r.function,
                    r.checks,
                    r.worst,
                    r.against,
                    if r.passed() { "" } else { "  FAIL" }
                );
            }
        }
    }
    if a.json {
        println!(
            "{}",
            json!({"ok": !failed, "tolerance": TOLERANCE, "samples": SAMPLES, "seed": SEED, "rows": rows})
        );
    } else if failed {
        println!("verification FAILED");
    } else {
        println!("all functions agree with finite differences (tolerance {TOLERANCE:e})");
    }
    if failed {
        eprintln!("error: verification failed");
        Err(CliError::Reported)
    } else {
        Ok(())
    }
}
