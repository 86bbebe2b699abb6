//! The estimator's part of a spec: `[measurements]` (one sensor each, an expression of states and parameters with its noise standard
//! deviation) and `[process_noise]` (white-noise intensity per state rate), read from the TOML and resolved against the model with
//! located errors. Only models that declare `[measurements]` get estimator functions, so every other model's code is unchanged.

use crate::error::{Diagnostic, Problem, SourceMap};
use crate::expr::{Expr, SymId};
use crate::front::model::Kind;
use crate::front::spec::{Entry, Value};
use toml_edit::Item;

/// `[measurements]` and `[process_noise]` as read (names resolved in the model stage).
#[derive(Clone, Debug, Default)]
pub struct RawEstimation {
    /// Offset of the `[measurements]` header, when the spec has one.
    pub measurements_offset: Option<usize>,
    pub measurements: Vec<RawMeasurement>,
    pub process_noise_offset: Option<usize>,
    /// STATE = Q, as entries (the value a number).
    pub process_noise: Vec<Entry>,
}

/// One `NAME = { expr = "EXPR", sd = SD }`.
#[derive(Clone, Debug)]
pub struct RawMeasurement {
    /// The expression as an entry named after the measurement (offsets point into the string, for parse errors).
    pub expr: Entry,
    pub sd: f64,
    pub sd_offset: usize,
}

/// Reads the top-level table `key` (`measurements` or `process_noise`) into `out`; shape errors are pushed to `errs`.
pub fn read(
    src: &SourceMap,
    key: &str,
    item: &Item,
    off: usize,
    errs: &mut Vec<Diagnostic>,
    out: &mut RawEstimation,
) {
    let Some(t) = item.as_table_like() else {
        errs.push(src.error(
            off,
            Problem::WrongType {
                entry: key.to_string(),
                expected: "a table",
            },
        ));
        return;
    };
    let measurements = key == "measurements";
    if measurements {
        out.measurements_offset = Some(off);
    } else {
        out.process_noise_offset = Some(off);
    }
    for (name, item) in t.iter() {
        let key_offset = t.key(name).and_then(|k| k.span()).map_or(off, |s| s.start);
        if !measurements {
            let v = item.as_value();
            let value_offset = v.and_then(|v| v.span()).map_or(key_offset, |s| s.start);
            let value =
                match v.and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64))) {
                    Some(x) => Value::Num(x),
                    None => Value::Other(v.map_or("a table", |v| v.type_name())),
                };
            out.process_noise.push(Entry {
                name: name.to_string(),
                key_offset,
                value,
                value_offset,
                exact_offsets: true,
            });
            continue;
        }
        match measurement(src, name, key_offset, item) {
            Some(m) => out.measurements.push(m),
            None => errs.push(
                src.error(key_offset, Problem::MeasurementShape { name: name.to_string() })
                    .with_note("for example `gyro_x = { expr = \"wx\", sd = 0.01 }` (sd in the expression's unit)"),
            ),
        }
    }
}

/// `{ expr = "EXPR", sd = SD }` (an inline table or a sub-table), or None for any other shape.
fn measurement(
    src: &SourceMap,
    name: &str,
    key_offset: usize,
    item: &Item,
) -> Option<RawMeasurement> {
    let t = item.as_table_like()?;
    if t.len() != 2 {
        return None;
    }
    let e = t.get("expr")?.as_value()?;
    let text = e.as_str()?;
    let span = e.span().unwrap_or(key_offset..key_offset);
    let raw = src.text.get(span.clone()).unwrap_or("");
    // A one-line basic or literal string whose content equals the source bytes: parse errors can point inside it.
    let quoted = raw.len() >= 2
        && (raw.starts_with('"') || raw.starts_with('\''))
        && !raw.starts_with("\"\"\"")
        && !raw.starts_with("'''");
    let exact = quoted && &raw[1..raw.len() - 1] == text;
    let sd = t.get("sd")?.as_value()?;
    let sd_offset = sd.span().map_or(key_offset, |s| s.start);
    let sd = sd
        .as_float()
        .or_else(|| sd.as_integer().map(|i| i as f64))?;
    Some(RawMeasurement {
        expr: Entry {
            name: name.to_string(),
            key_offset,
            value: Value::Str(text.to_string()),
            value_offset: span.start + usize::from(quoted),
            exact_offsets: exact,
        },
        sd,
        sd_offset,
    })
}

/// One resolved sensor.
#[derive(Clone, Debug)]
pub struct Measurement {
    pub name: String,
    /// h_m with definitions substituted: states and parameters only.
    pub expr: Expr,
    pub sd: f64,
    /// The expression as written, for documentation and `feedlin_model::Measurement::expr`.
    pub text: String,
    pub offset: usize,
}

/// The resolved `[measurements]` and `[process_noise]` of a model.
#[derive(Clone, Debug)]
pub struct Estimation {
    pub measurements: Vec<Measurement>,
    /// (index in `[states]` order, q), in file order.
    pub process_noise: Vec<(usize, f64)>,
}

/// Resolves the raw tables against the model's symbols (the model stage); None without `[measurements]` or on an error (pushed to `b.errs`).
pub(crate) fn resolve(
    b: &mut crate::front::model::Builder<'_>,
    raw: &RawEstimation,
    states: &[SymId],
) -> Option<Estimation> {
    let Some(moff) = raw.measurements_offset else {
        if let Some(off) = raw.process_noise_offset {
            b.errs.push(b.src.error(
                off,
                Problem::EstimationIncomplete {
                    detail: "[process_noise] without [measurements]: the noise is for the estimator, which needs sensors".into(),
                },
            ));
        }
        return None;
    };
    if raw.measurements.is_empty() && raw.measurements_offset.is_some() {
        b.errs.push(b.src.error(
            moff,
            Problem::EstimationIncomplete {
                detail: "[measurements] declares no sensor".into(),
            },
        ));
    }
    let before = b.errs.len();
    let measurements: Vec<Measurement> = raw
        .measurements
        .iter()
        .filter_map(|rm| resolve_measurement(b, rm))
        .collect();
    let process_noise = process_noise(b, &raw.process_noise, states);
    (b.errs.len() == before && !measurements.is_empty()).then_some(Estimation {
        measurements,
        process_noise,
    })
}

/// One sensor resolved: its name valid, its expression over parameters, states and definitions (never an input), its noise positive.
fn resolve_measurement(
    b: &mut crate::front::model::Builder<'_>,
    rm: &RawMeasurement,
) -> Option<Measurement> {
    let e = &rm.expr;
    if !crate::expr::ident::is_name(&e.name) {
        b.errs.push(
            b.src
                .error(
                    e.key_offset,
                    Problem::InvalidName {
                        name: e.name.clone(),
                    },
                )
                .with_note("names are ASCII letters, digits and `_`, not starting with a digit"),
        );
        return None;
    }
    // Inputs parse, so that using one is the specific error below rather than an unknown symbol.
    let Some(n) = b.named(
        e,
        &[Kind::Param, Kind::State, Kind::Input, Kind::Def],
        "measurement",
    ) else {
        return None;
    };
    let mut used = vec![];
    n.expr.symbols(&mut used);
    if let Some(&u) = used.iter().find(|&&k| b.syms[k].kind == Kind::Input) {
        b.errs.push(
            b.src
                .error(e.value_offset, Problem::MeasurementDependsOnInput { name: e.name.clone(), input: b.syms[u].name.clone() })
                .with_note("the estimator predicts y from its state estimate alone (a feedthrough term would need the input at every update)"),
        );
        return None;
    }
    if !(rm.sd.is_finite() && rm.sd > 0.0) {
        b.errs.push(
            b.src
                .error(rm.sd_offset, Problem::EstimationValue { name: e.name.clone(), what: "standard deviation", value: rm.sd })
                .with_note("a sensor with zero noise makes the innovation covariance singular once the filter has converged on it"),
        );
        return None;
    }
    Some(Measurement {
        name: n.name,
        expr: n.expr,
        sd: rm.sd,
        text: n.text,
        offset: e.key_offset,
    })
}

/// The `[process_noise]` entries resolved to (state index, intensity), each a state's, finite and non-negative.
fn process_noise(
    b: &mut crate::front::model::Builder<'_>,
    raw: &[Entry],
    states: &[SymId],
) -> Vec<(usize, f64)> {
    let mut process_noise = vec![];
    for e in raw {
        let Some(i) = states.iter().position(|&k| b.syms[k].name == e.name) else {
            let names: Vec<&str> = states.iter().map(|&k| b.syms[k].name.as_str()).collect();
            b.errs.push(
                b.src
                    .error(
                        e.key_offset,
                        Problem::ProcessNoiseNotState {
                            name: e.name.clone(),
                        },
                    )
                    .with_note(format!("plant states: {}", names.join(", "))),
            );
            continue;
        };
        match e.value {
            Value::Num(q) if q.is_finite() && q >= 0.0 => process_noise.push((i, q)),
            Value::Num(q) => b.errs.push(b.src.error(
                e.value_offset,
                Problem::EstimationValue {
                    name: e.name.clone(),
                    what: "process-noise intensity",
                    value: q,
                },
            )),
            _ => b.errs.push(b.src.error(
                e.key_offset,
                Problem::WrongType {
                    entry: format!("process_noise.{}", e.name),
                    expected: "a number (intensity per sqrt(Hz))",
                },
            )),
        }
    }
    process_noise
}
