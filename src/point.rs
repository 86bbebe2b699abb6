//! Evaluation points: reads `POINT.json` (states, actuator states, parameters and the laws' virtual inputs `v` and `v_full`, by name or as arrays) into the slices the generated functions take.

use feedlin_model::Model;
use serde_json::Value;

/// A fully specified evaluation point of one model.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub x: Vec<f64>,
    pub xa: Vec<f64>,
    pub p: Vec<f64>,
    /// The plant law's virtual input, one per output (`"v"`), if given.
    pub v: Option<Vec<f64>>,
    /// The classical full law's virtual input (`"v_full"`, models with actuators), if given.
    pub v_full: Option<Vec<f64>>,
}

fn read_group(
    v: Option<&Value>,
    names: &[&str],
    what: &str,
    defaults: Option<&[f64]>,
) -> Result<Vec<f64>, String> {
    let Some(v) = v else {
        return match defaults {
            Some(d) => Ok(d.to_vec()),
            None if names.is_empty() => Ok(vec![]),
            None => Err(format!(
                "missing \"{what}\" (expected {} values: {})",
                names.len(),
                names.join(", ")
            )),
        };
    };
    match v {
        Value::Array(a) => {
            if a.len() != names.len() {
                return Err(format!(
                    "\"{what}\" has {} values, expected {} ({})",
                    a.len(),
                    names.len(),
                    names.join(", ")
                ));
            }
            a.iter()
                .enumerate()
                .map(|(i, x)| {
                    x.as_f64()
                        .ok_or_else(|| format!("\"{what}\"[{i}] is not a number"))
                })
                .collect()
        }
        Value::Object(o) => {
            for k in o.keys() {
                if !names.contains(&k.as_str()) {
                    return Err(format!(
                        "unknown name \"{k}\" in \"{what}\" (known: {})",
                        names.join(", ")
                    ));
                }
            }
            names
                .iter()
                .enumerate()
                .map(|(i, n)| match o.get(*n) {
                    Some(x) => x
                        .as_f64()
                        .ok_or_else(|| format!("\"{what}\".{n} is not a number")),
                    None => match defaults {
                        Some(d) => Ok(d[i]),
                        None => Err(format!("missing \"{n}\" in \"{what}\"")),
                    },
                })
                .collect()
        }
        _ => Err(format!("\"{what}\" must be an object or an array")),
    }
}

impl Point {
    /// Parses a point for a model; parameters default to the spec's values.
    pub fn from_json(model: &dyn Model, v: &Value) -> Result<Point, String> {
        let info = model.info();
        let Value::Object(o) = v else {
            return Err("the point must be a JSON object".into());
        };
        for k in o.keys() {
            if !["states", "actuator_states", "parameters", "v", "v_full"].contains(&k.as_str()) {
                return Err(format!(
                    "unknown key \"{k}\" (expected states, actuator_states, parameters, v, v_full)"
                ));
            }
        }
        let x = read_group(o.get("states"), info.state_names, "states", None)?;
        let xa = if info.has_actuators {
            read_group(
                o.get("actuator_states"),
                info.actuator_state_names,
                "actuator_states",
                None,
            )?
        } else {
            vec![]
        };
        if !info.has_actuators && o.contains_key("actuator_states") {
            return Err(format!(
                "model {} has no actuators, but the point gives \"actuator_states\"",
                info.name
            ));
        }
        let p = read_group(
            o.get("parameters"),
            info.param_names,
            "parameters",
            Some(info.param_defaults),
        )?;
        let virtual_input = |key: &str| {
            o.get(key)
                .map(|v| read_group(Some(v), info.output_names, key, None))
                .transpose()
        };
        let v = virtual_input("v")?;
        if !info.has_actuators && o.contains_key("v_full") {
            return Err(format!(
                "model {} has no actuators, so no full law for \"v_full\"",
                info.name
            ));
        }
        let v_full = virtual_input("v_full")?;
        Ok(Point {
            x,
            xa,
            p,
            v,
            v_full,
        })
    }
}
