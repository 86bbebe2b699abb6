//! Run records: the `summary.json` that `simulate` and `sweep` write beside their CSVs and figures, with the full configuration, the model's identity and the command that repeats the run.
//!
//! The configuration is taken apart field by field without `..`, so a field added to [`Config`] does not compile here until it is recorded (and repeated by [`command`]).

use crate::sim::{Case, Config, Integrator, Scenario};
use crate::Model;
use serde_json::{json, Map, Value};

/// A parameter set by name: `(name, value)` pairs in spec order.
fn named(model: &dyn Model, values: &[f64]) -> Value {
    let names = model.info().param_names;
    Value::Object(
        names
            .iter()
            .zip(values)
            .map(|(n, v)| (n.to_string(), json!(v)))
            .collect::<Map<_, _>>(),
    )
}

/// What the user changed on the command line besides the flags with their own field.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    /// `--param NAME=VALUE`, in the order given.
    pub params: Vec<(String, f64)>,
    /// `--model-error PCT`.
    pub model_error: Option<f64>,
    /// `simulate --replay FILE` (a Monte Carlo run's parameters and initial states), as given.
    pub replay: Option<String>,
}

/// The configuration of a run as JSON, every field of [`Config`] included.
pub fn config_json(model: &dyn Model, cfg: &Config, ov: &Overrides) -> Value {
    let Config {
        case,
        from_rest,
        controller,
        wc,
        inner_gain,
        filter_tau,
        dt,
        integrator,
        t_end,
        output_dt,
        plant_params,
        ctrl_params,
        state_bound,
        error_bound,
        reference,
        reference_shape,
        integral,
        sample_rate,
        limits,
        limits_method,
        command_filter,
        // Recorded as the start and reference they give (scenario_json) and repeated by `command`.
        initial: _,
        target: _,
        fused,
        estimator,
    } = cfg;
    let wc_used = wc.clone().unwrap_or_else(|| crate::sim::default_wc(model));
    let integrator = match integrator {
        Integrator::Rk4 => json!({"method": "rk4", "dt": dt}),
        Integrator::Dp45 { rtol } => {
            json!({"method": "dp45", "rtol": rtol, "atol": rtol * 1e-3, "h_max": output_dt})
        }
    };
    let mut j = json!({
        "case": case.number(),
        "from_rest": from_rest,
        "controller": super::values::controller_name(*controller),
        "wc": wc_used,
        "wc_default": wc.is_none(),
        "inner_gain": inner_gain,
        "filter_tau": filter_tau,
        "dt": dt,
        "integrator": integrator,
        "t_end": t_end,
        "output_dt": output_dt,
        "state_bound": state_bound,
        "error_bound": error_bound,
        "reference_shape": reference.name(),
        "reference_timing": {"duration_s": reference_shape.duration, "period_s": reference_shape.period, "radius": reference_shape.radius},
        "integral": integral,
        "sample_rate_hz": sample_rate,
        "actuator_limits": {"input": limits.input.iter().map(|(a, b)| json!([num(*a), num(*b)])).collect::<Vec<_>>(),
                            "state": limits.state.iter().map(|(a, b)| json!([num(*a), num(*b)])).collect::<Vec<_>>(),
                            "state_rate": limits.rate.iter().map(|(a, b)| json!([num(*a), num(*b)])).collect::<Vec<_>>()},
        "limits_method": limits_method.name(),
        "command_filter": {"wn": command_filter.wn, "zeta": command_filter.zeta},
        "parameters": {
            "plant": named(model, plant_params),
            "controller": named(model, ctrl_params),
            "overrides": ov.params.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<Map<_, _>>(),
            "model_error_pct": ov.model_error,
        },
    });
    // Only when on, so a table run's record keeps its keys.
    if *fused {
        j["kernels"] = json!("fused");
    }
    // Only runs on the estimate, so every other record keeps its keys.
    if let Some(est) = estimator {
        j["estimator"] = est.json(model);
    }
    j
}

/// Values by name.
fn by_name(names: &[&str], values: &[f64]) -> Value {
    Value::Object(
        names
            .iter()
            .zip(values)
            .map(|(n, v)| (n.to_string(), num(*v)))
            .collect(),
    )
}

/// Where a run started and what it tracked, as plain JSON objects by name: `initial_state`, `initial_actuator_state` (models with actuators),
/// `reference` (per output), `reference_reachable`, the `equilibrium` (state and input) that holds the reference or null, and the set-up's `warnings`.
pub fn scenario_json(model: &dyn Model, sc: &Scenario) -> Map<String, Value> {
    let info = model.info();
    let mut m = Map::new();
    m.insert("initial_state".into(), by_name(info.state_names, &sc.x0));
    if info.has_actuators {
        m.insert(
            "initial_actuator_state".into(),
            by_name(info.actuator_state_names, &sc.xa0),
        );
    }
    m.insert("reference".into(), by_name(info.output_names, &sc.y_ref));
    m.insert("reference_reachable".into(), json!(sc.reachable()));
    let eq = sc.equilibrium.as_ref().map_or(Value::Null, |e| {
        json!({"state": by_name(info.state_names, &e.x), "input": by_name(info.input_names, &e.u)})
    });
    m.insert("equilibrium".into(), eq);
    m.insert("warnings".into(), json!(sc.warnings));
    m
}

/// The arguments (after the program name, before `--out-dir`) that repeat a run: every value written out, so a later change of a default does not change the repeat.
/// Numbers print in Rust's shortest round-trip form, so the repeat uses the same bits.
pub fn command(
    sub: &str,
    model: &dyn Model,
    cfg: &Config,
    ov: &Overrides,
    case: Option<Case>,
    format: &str,
) -> Vec<String> {
    let mut a: Vec<String> = vec![sub.into()];
    a.extend(model_args(model));
    let mut push = |k: &str, v: String| {
        a.push(k.into());
        a.push(v);
    };
    if let Some(c) = case {
        push("--case", c.to_string());
    }
    push(
        "--controller",
        super::values::controller_name(cfg.controller).into(),
    );
    if let Some(wc) = &cfg.wc {
        let list: Vec<String> = wc.iter().map(|w| w.to_string()).collect();
        push("--wc", list.join(","));
    }
    push("--c", cfg.inner_gain.to_string());
    push("--filter-tau", cfg.filter_tau.to_string());
    push("--dt", cfg.dt.to_string());
    let method = match cfg.integrator {
        Integrator::Rk4 => "rk4",
        Integrator::Dp45 { .. } => "dp45",
    };
    push("--integrator", method.into());
    push("--t-end", cfg.t_end.to_string());
    let info = model.info();
    for &(i, v) in &cfg.initial {
        push("--initial", format!("{}={v}", info.state_names[i]));
    }
    for &(i, v) in &cfg.target {
        push("--target", format!("{}={v}", info.output_names[i]));
    }
    for (n, v) in &ov.params {
        push("--param", format!("{n}={v}"));
    }
    if let Some(p) = ov.model_error {
        push("--model-error", p.to_string());
    }
    push("--reference", cfg.reference.name());
    match &cfg.estimator {
        Some(est) => {
            push("--estimator", "ekf".into());
            push("--measurement-rate", est.rate.to_string());
            push("--noise-seed", est.noise_seed.to_string());
            for &(i, v) in &est.initial_estimate {
                push("--initial-estimate", format!("{}={v}", info.state_names[i]));
            }
        }
        None => {
            if let Some(r) = cfg.sample_rate {
                push("--sample-rate", r.to_string());
            }
        }
    }
    push("--format", format.into());
    if cfg.fused {
        push("--kernels", "fused".into());
    }
    if let Some(r) = &ov.replay {
        push("--replay", r.clone());
    }
    if cfg.from_rest {
        a.push("--from-rest".into());
    }
    if cfg.integral {
        a.push("--integral".into());
    }
    if cfg
        .limits
        .input
        .iter()
        .chain(&cfg.limits.state)
        .chain(&cfg.limits.rate)
        .any(|(lo, hi)| lo.is_finite() || hi.is_finite())
    {
        a.push("--limits".into());
        a.push("--limits-method".into());
        a.push(cfg.limits_method.name().into());
        a.push("--filter-wn".into());
        a.push(cfg.command_filter.wn.to_string());
        a.push("--filter-zeta".into());
        a.push(cfg.command_filter.zeta.to_string());
    }
    a
}

/// JSON has no infinity: an absent bound is null.
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// 64-bit FNV-1a: a small stable hash (std's hasher may change between releases).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// A fingerprint of the compiled model: FNV-1a over its description (names, descriptions, defaults as bits, relative degrees, factored determinants, singular sets, function table).
/// The generated `ModelInfo` carries the spec's path but not its text, so this identifies the model as compiled, which changes whenever the spec's meaning does.
pub fn fingerprint(model: &dyn Model) -> String {
    let i = model.info();
    let mut s = String::new();
    let mut add = |k: &str, parts: &[&str]| {
        s.push_str(k);
        for p in parts {
            s.push('\u{1f}');
            s.push_str(p);
        }
        s.push('\u{1e}');
    };
    add("name", &[i.name, i.doc, i.spec_path]);
    add("states", i.state_names);
    add("state_descriptions", i.state_descriptions);
    add("inputs", i.input_names);
    add("input_descriptions", i.input_descriptions);
    add("outputs", i.output_names);
    add("actuator_states", i.actuator_state_names);
    add("actuator_inputs", i.actuator_input_names);
    add("actuator_outputs", i.actuator_output_names);
    add("parameters", i.param_names);
    let defaults: Vec<String> = i
        .param_defaults
        .iter()
        .map(|v| format!("{:016x}", v.to_bits()))
        .collect();
    let degrees = format!(
        "{:?} {:?} {:?}",
        i.relative_degrees, i.full_relative_degrees, i.actuator_relative_degrees
    );
    let functions: Vec<String> = i
        .functions
        .iter()
        .map(|f| {
            format!(
                "{} {}x{} {}",
                f.name,
                f.rows,
                f.cols,
                f.args
                    .iter()
                    .map(|a| a.name())
                    .collect::<Vec<_>>()
                    .join(",")
            )
        })
        .collect();
    let d: Vec<&str> = defaults.iter().map(String::as_str).collect();
    add("defaults", &d);
    add(
        "det",
        &[
            &degrees,
            i.det_beta_factored,
            i.singular_set,
            i.full_det_beta_factored,
            i.full_singular_set,
        ],
    );
    let f: Vec<&str> = functions.iter().map(String::as_str).collect();
    add("functions", &f);
    format!("fnv1a64:{:016x}", fnv1a(s.as_bytes()))
}

/// How a command names its model: `NAME` for a compiled one, `--spec PATH` for one loaded from a spec file.
pub fn model_args(model: &dyn Model) -> Vec<String> {
    #[cfg(feature = "generator")]
    if let Some(p) = crate::loaded::spec_path(model) {
        return vec!["--spec".into(), p];
    }
    vec![model.info().name.into()]
}

/// Where a record came from: feedlin's version, the program, the model's spec path, the hash of the spec text the generator read, and the compiled model's fingerprint.
pub fn provenance(program: &str, model: &dyn Model) -> Value {
    json!({
        "feedlin_version": env!("CARGO_PKG_VERSION"),
        "program": program,
        "model": model.info().name,
        "spec_path": model.info().spec_path,
        "spec_hash": format!("fnv1a64:{}", model.info().spec_hash),
        "model_fingerprint": fingerprint(model),
    })
}

/// Writes `value` as pretty JSON to `path`.
pub fn write(path: &std::path::Path, value: &Value) -> Result<(), super::CliError> {
    let text = serde_json::to_string_pretty(value).unwrap_or_default() + "\n";
    std::fs::write(path, text)
        .map_err(|e| super::CliError::Failed(format!("cannot write {}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_differ_between_models_and_are_stable() {
        let fps: Vec<String> = crate::MODELS.iter().map(|m| fingerprint(*m)).collect();
        for (i, a) in fps.iter().enumerate() {
            assert!(a.starts_with("fnv1a64:") && a.len() == 8 + 16, "{a}");
            assert_eq!(*a, fingerprint(crate::MODELS[i]));
            for b in &fps[i + 1..] {
                assert_ne!(a, b);
            }
        }
        // FNV-1a test vector: "a" -> af63dc4c8601ec8c.
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn config_json_names_every_parameter_with_plant_and_controller_values() {
        let m = crate::find("trirotor").unwrap();
        let mut cfg = Config::new(m, Case::TwoStage);
        cfg.set_param(m, "tau_s", 0.2).unwrap();
        cfg.model_error(5.0);
        let ov = Overrides {
            params: vec![("tau_s".into(), 0.2)],
            model_error: Some(5.0),
            replay: None,
        };
        let v = config_json(m, &cfg, &ov);
        assert_eq!(v["parameters"]["plant"]["tau_s"], 0.2);
        let ctrl = v["parameters"]["controller"]["tau_s"].as_f64().unwrap();
        assert!((ctrl - 0.21).abs() < 1e-15);
        assert_eq!(v["parameters"]["overrides"]["tau_s"], 0.2);
        assert_eq!(v["integrator"]["method"], "rk4");
        assert_eq!(v["wc"].as_array().unwrap().len(), 6);
        let cmd = command("simulate", m, &cfg, &ov, Some(Case::TwoStage), "svg");
        let s = cmd.join(" ");
        assert!(s.starts_with("simulate trirotor --case 3 "), "{s}");
        assert!(
            s.contains("--param tau_s=0.2") && s.contains("--model-error 5"),
            "{s}"
        );
    }
}
