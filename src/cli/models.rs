//! `feedlin models`: the compiled-in models, one name per line, or as JSON with their dimensions and relative degrees.

use super::{CliError, Models};
use serde_json::json;

#[derive(clap::Args)]
pub struct ModelsArgs {
    /// Print one JSON document on stdout: name, description, spec, dimensions and relative degrees of every model
    #[arg(long)]
    json: bool,
}

pub fn run(models: Models, a: &ModelsArgs) -> Result<(), CliError> {
    if !a.json {
        for m in models {
            println!("{}", m.info().name);
        }
        return Ok(());
    }
    let list: Vec<_> = models
        .iter()
        .map(|m| {
            let i = m.info();
            json!({
                "name": i.name,
                "doc": i.doc,
                "spec_path": i.spec_path,
                "states": i.state_names,
                "inputs": i.input_names,
                "outputs": i.output_names,
                "parameters": i.param_names.iter().zip(i.param_defaults).map(|(n, v)| (n.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "relative_degrees": i.relative_degrees,
                "has_actuators": i.has_actuators,
                "actuator_states": i.actuator_state_names,
                "actuator_inputs": i.actuator_input_names,
                "full_relative_degrees": if i.has_actuators { json!(i.full_relative_degrees) } else { json!(null) },
                "det_beta": i.det_beta_factored,
                "singular_set": i.singular_set,
                "undefined_where": i.undefined_where,
                "zero_dynamics": zero_dynamics(i, "plant"),
                "full_singular_set": if i.has_actuators { json!(i.full_singular_set) } else { json!(null) },
                "full_undefined_where": if i.has_actuators { json!(i.full_undefined_where) } else { json!(null) },
            })
        })
        .collect();
    println!("{}", json!({ "models": list }));
    Ok(())
}

/// The embedded report's zero-dynamics object of one system (null where the report has none).
fn zero_dynamics(i: &crate::ModelInfo, system: &str) -> serde_json::Value {
    serde_json::from_str::<serde_json::Value>(i.report_json)
        .ok()
        .and_then(|r| r.get(system)?.get("zero_dynamics").cloned())
        .unwrap_or(serde_json::Value::Null)
}
