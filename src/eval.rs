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

/// The keys every system of `feedlin eval` has beyond b, beta and det beta (DESIGN.md section 4c): normal-form coordinates `t`, `alpha`
/// (null where it cannot be evaluated), `singularity_margin`, `singular` (the law refuses this point as singular) and, given a virtual input,
/// `law`: `{"u": [...]}`, `{"error": "singular", "margin": m}` or `{"error": "non_finite"}`.
fn law_keys(
    model: &dyn Model,
    sys: System,
    a: &Args<'_>,
    v: Option<&[f64]>,
    out: &mut Value,
) -> Result<(), String> {
    out["t"] = nums(&call(model, Function::T(sys), a)?);
    let alpha = law_value(model, Function::Alpha(sys), a)?;
    out["singular"] = json!(matches!(alpha, Err(LawError::Singular { .. })));
    out["alpha"] = alpha.map_or(Value::Null, |u| nums(&u));
    out["singularity_margin"] = num(call(model, Function::SingularityMargin(sys), a)?[0]);
    if let Some(v) = v {
        let with_v = Args { v, ..*a };
        out["law"] = match law_value(model, Function::Law(sys), &with_v)? {
            Ok(u) => json!({"u": nums(&u)}),
            Err(LawError::Singular { margin }) => {
                json!({"error": "singular", "margin": num(margin)})
            }
            Err(_) => json!({"error": "non_finite"}),
        };
    }
    Ok(())
}

/// A law-like function (a law or alpha): its value, or the law's own refusal (singular, non-finite); any other error (a missing function, a wrong length) is a failure.
fn law_value(
    model: &dyn Model,
    id: Function,
    a: &Args<'_>,
) -> Result<Result<Vec<f64>, LawError>, String> {
    let info = model.info();
    let f = info
        .get(id)
        .ok_or_else(|| format!("model {} has no function `{}`", info.name, id.name()))?;
    let mut out = vec![0.0; f.rows * f.cols];
    match model.call_fn(id, a, &mut out) {
        Ok(()) => Ok(Ok(out)),
        Err(e @ (LawError::Singular { .. } | LawError::NonFinite)) => Ok(Err(e)),
        Err(e) => Err(format!("{}: {e}", id.name())),
    }
}

/// The JSON object of `feedlin eval` (DESIGN.md sections 4 and 4c).
pub fn eval_json(model: &dyn Model, pt: &Point) -> Result<Value, String> {
    let info = model.info();
    let a = Args {
        x: &pt.x,
        xa: &pt.xa,
        p: &pt.p,
        ..Default::default()
    };
    let mut plant = json!({
        "relative_degrees": info.relative_degrees,
        "b": nums(&call(model, Function::B(System::Plant), &a)?),
        "beta": mat(&call_rows(model, Function::Beta(System::Plant), &a)?),
        "det_beta": num(call(model, Function::DetBeta(System::Plant), &a)?[0]),
    });
    law_keys(model, System::Plant, &a, pt.v.as_deref(), &mut plant)?;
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
        law_keys(model, System::Full, &a, pt.v_full.as_deref(), &mut full)?;
        out["full"] = full;
    }
    Ok(out)
}
