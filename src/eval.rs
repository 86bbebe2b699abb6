//! Slice-level evaluation of any compiled-in model's generated functions, and the JSON of `feedlin eval`.

use crate::point::Point;
use feedlin_model::{Args, Function, LawError, Model, System};
use serde_json::{json, Value};

/// Evaluates a generated function; returns its row-major values (allocates: for set-up and reports, not for inner loops).
pub fn call(model: &dyn Model, id: Function, a: &Args<'_>) -> Result<Vec<f64>, String> {
    Ok(call_shaped(model, id, a)?.0)
}

/// Evaluates a function and reshapes it into rows.
pub fn call_rows(model: &dyn Model, id: Function, a: &Args<'_>) -> Result<Vec<Vec<f64>>, String> {
    let (v, cols) = call_shaped(model, id, a)?;
    Ok(v.chunks(cols.max(1)).map(|c| c.to_vec()).collect())
}

/// Row-major values and the number of columns.
fn call_shaped(model: &dyn Model, id: Function, a: &Args<'_>) -> Result<(Vec<f64>, usize), String> {
    let info = model.info();
    let idx = info
        .index(id)
        .ok_or_else(|| format!("model {} has no function `{}`", info.name, id.name()))?;
    let f = &info.functions[idx];
    let mut out = vec![0.0; f.rows * f.cols];
    model
        .call(idx, a, &mut out)
        .map_err(|e: LawError| format!("{}: {e}", id.name()))?;
    Ok((out, f.cols))
}

fn num(v: f64) -> Value {
    // JSON has no NaN or infinity; an undefined value (on a singular set) is null.
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

fn nums(v: &[f64]) -> Value {
    Value::Array(v.iter().map(|&x| num(x)).collect())
}

fn mat(rows: &[Vec<f64>]) -> Value {
    Value::Array(rows.iter().map(|r| nums(r)).collect())
}

/// The JSON object of `feedlin eval` (DESIGN.md section 4).
pub fn eval_json(model: &dyn Model, pt: &Point) -> Result<Value, String> {
    let info = model.info();
    let a = Args {
        x: &pt.x,
        xa: &pt.xa,
        p: &pt.p,
        ..Default::default()
    };
    let plant = json!({
        "relative_degrees": info.relative_degrees,
        "b": nums(&call(model, Function::B(System::Plant), &a)?),
        "beta": mat(&call_rows(model, Function::Beta(System::Plant), &a)?),
        "det_beta": num(call(model, Function::DetBeta(System::Plant), &a)?[0]),
    });
    let mut out = json!({"model": info.name, "plant": plant});
    if info.has_actuators {
        let mut full = json!({
            "relative_degrees": info.full_relative_degrees,
            "b": nums(&call(model, Function::B(System::Full), &a)?),
            "beta": mat(&call_rows(model, Function::Beta(System::Full), &a)?),
            "det_beta": num(call(model, Function::DetBeta(System::Full), &a)?[0]),
            "n": mat(&call_rows(model, Function::N, &a)?),
        });
        if info.has_c1c2 {
            full["c1"] = mat(&call_rows(model, Function::C1, &a)?);
            full["c2"] = nums(&call(model, Function::C2, &a)?);
        }
        out["full"] = full;
    }
    Ok(out)
}
