//! `feedlin report MODEL [--json]`: the generator's report of a compiled-in model (relative degrees, zero dynamics, factored determinants,
//! singular sets, operation counts), embedded at build time, so users of the Builder need not install `feedlin-codegen` (and compile symbolica again).

use super::{find, CliError, Models};

#[derive(clap::Args)]
pub struct ReportArgs {
    /// Model name (see `models`)
    model: String,
    /// Print the report as one JSON document on stdout (the same document as `feedlin-codegen report SPEC --json`)
    #[arg(long)]
    json: bool,
}

pub fn run(models: Models, a: &ReportArgs) -> Result<(), CliError> {
    let info = find(models, &a.model)?.info();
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
