//! `feedlin eval MODEL --at POINT.json`: the compiled generated functions at one point, printed as the JSON object of DESIGN.md section 4.

use super::{CliError, Models};
use crate::{eval::eval_json, point::Point};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Model name (see `models`)
    #[arg(value_name = "MODEL", required_unless_present = "spec")]
    model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    spec: Option<std::path::PathBuf>,
    /// The point: {"states": ..., "actuator_states": ..., "parameters": ..., "v": ..., "v_full": ...}, by name or as arrays in spec order
    #[arg(long, value_name = "POINT.json")]
    at: PathBuf,
}

pub fn run(models: Models, a: &EvalArgs) -> Result<(), CliError> {
    let m = super::target(models, a.model.as_deref(), a.spec.as_deref())?;
    let path = a.at.display();
    let text = std::fs::read_to_string(&a.at)
        .map_err(|e| CliError::Failed(format!("cannot read {path}: {e}")))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| CliError::Failed(format!("{path}: invalid JSON: {e}")))?;
    let pt = Point::from_json(m, &v).map_err(|e| CliError::Failed(format!("{path}: {e}")))?;
    println!("{}", eval_json(m, &pt).map_err(CliError::Failed)?);
    Ok(())
}
