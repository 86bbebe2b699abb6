//! `feedlin report MODEL [--json]`: the generator's report of a compiled-in model (relative degrees, zero dynamics, factored determinants,
//! singular sets, operation counts), embedded at build time, so users of the Builder need not install `feedlin-codegen` (and compile symbolica again).

use super::{CliError, Models};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// Model name (see `models`)
    #[arg(value_name = "MODEL", required_unless_present = "spec")]
    model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    spec: Option<std::path::PathBuf>,
    /// Print the report as one JSON document on stdout (the same document as `feedlin-codegen report SPEC --json`)
    #[arg(long)]
    json: bool,
}

pub fn run(models: Models, a: &ReportArgs) -> Result<(), CliError> {
    let info = super::target(models, a.model.as_deref(), a.spec.as_deref())?.info();
    if a.json {
        // The embedded text is pretty-printed; one line keeps stdout one JSON document per line like the other `--json` commands.
        let v: serde_json::Value = serde_json::from_str(info.report_json).map_err(|e| {
            CliError::Failed(format!(
                "the embedded report of {} is not JSON: {e}",
                info.name
            ))
        })?;
        println!("{v}");
    } else {
        print!("{}", info.report_text);
    }
    Ok(())
}
