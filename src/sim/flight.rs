//! `feedlin sweep MODEL --flight`: the flight-engineering figures of issue 13 for a model with actuators (Cases 3 and 4): circle tracking, integral action under a 10 % modelling error, actuator limits, and the controller sample rate, as CSVs and SVGs.
//!
//! Files (stems): `flight_circle` (x-y plane and tracking errors), `flight_integral` (outputs with
//! and without integral action), `flight_limits` (Cases 3 and 4 under the spec's limits),
//! `sweep_sample_rate` (case x rate), `sweep_limits_case3` and `sweep_limits_case4` (the spec's
//! limits scaled per actuator group, e.g. motor speeds and servo angles).

use super::reference::{planar_channels, ReferenceKind};
use super::sweep::{grid, write, Grid, Silent};
use super::{simulate, Case, Config, Limits, Run};
use crate::plot::{plot_panels, Panel};
use feedlin_model::Model;
use std::path::Path;

/// Sample rates of the sweep \[Hz\].
pub const RATES: [f64; 13] = [
    30.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 125.0, 150.0, 175.0, 200.0, 300.0, 1000.0,
];

/// Factors on the spec's limits per actuator group.
pub const LIMIT_SCALES: [f64; 7] = [0.6, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0];

/// Runs everything; `base` gives the common settings (its case is overridden).
pub fn figures(model: &dyn Model, dir: &Path, base: &Config) -> Result<(), String> {
    let info = model.info();
    if !info.has_actuators || !info.has_reference {
        return Err(format!(
            "--flight needs actuators and a reference map (Cases 3 and 4); model {} has {}",
            info.name,
            if info.has_actuators {
                "no reference map"
            } else {
                "no actuators"
            }
        ));
    }
    circle(model, dir, base)?;
    integral(model, dir, base)?;
    let spec = Limits::from_spec(info);
    if spec.is_free() {
        eprintln!(
            "{}: no [actuators.limits] in the spec, so no limit figures",
            info.name
        );
    } else {
        limits(model, dir, base, &spec)?;
    }
    let cases = [3.0, 4.0];
    let cells = grid(
        model,
        base,
        &RATES,
        &cases,
        "sample rate",
        &|c, rate, case| {
            c.case = Case::try_from(case as u8)?;
            c.sample_rate = Some(rate);
            Ok(())
        },
        &Silent,
    )?;
    let g = Grid {
        stem: "sweep_sample_rate".into(),
        title: format!(
            "{}: Cases 3 and 4 over the controller sample rate (zero-order hold)",
            info.name
        ),
        x_label: "sample rate [Hz]".into(),
        y_label: "case".into(),
        case: Case::TwoStage,
        xs: RATES.to_vec(),
        ys: cases.to_vec(),
        cells,
    };
    write(dir, &g, base.t_end, "svg")
}

fn with(model: &dyn Model, base: &Config, edit: impl FnOnce(&mut Config)) -> Result<Run, String> {
    let mut c = base.clone();
    edit(&mut c);
    simulate(model, &c)
}

fn series(r: &Run, f: impl Fn(&[f64], &[f64]) -> f64) -> Vec<(f64, f64)> {
    r.t.iter()
        .zip(r.y.iter().zip(&r.y_des))
        .map(|(t, (y, d))| (*t, f(y, d)))
        .collect()
}

fn label(r: &Run, what: &str) -> String {
    let mut s = format!("case {} {what}", r.summary.case);
    if r.summary.diverged {
        s.push_str(" (diverged)");
    }
    s
}

/// The circle in the plane of the planar channels (as x against y points) and the tracking error norm over time.
fn circle(model: &dyn Model, dir: &Path, base: &Config) -> Result<(), String> {
    let info = model.info();
    let ch = planar_channels(info.output_names);
    let (a, b) = (ch[0], *ch.get(1).unwrap_or(&ch[0]));
    let runs: Vec<Run> = [Case::TwoStage, Case::Classical]
        .iter()
        .map(|&case| {
            with(model, base, |c| {
                c.case = case;
                c.reference = ReferenceKind::Circle;
            })
        })
        .collect::<Result<_, _>>()?;
    let mut plane = vec![(
        "reference".to_string(),
        runs[0]
            .y_des
            .iter()
            .map(|d| (d[a], d[b]))
            .collect::<Vec<_>>(),
    )];
    let mut err = Vec::new();
    for r in &runs {
        plane.push((label(r, ""), r.y.iter().map(|y| (y[a], y[b])).collect()));
        err.push((
            label(r, "|error|"),
            series(r, |y, d| {
                y.iter()
                    .zip(d)
                    .map(|(p, q)| (p - q).powi(2))
                    .sum::<f64>()
                    .sqrt()
            }),
        ));
    }
    let panels = vec![
        Panel {
            title: format!(
                "{} against {} (horizontal axis: {})",
                info.output_names[b], info.output_names[a], info.output_names[a]
            ),
            y_label: info.output_names[b].to_string(),
            series: plane,
            distinct: true,
        },
        Panel {
            title: "tracking error, all outputs".into(),
            y_label: "|y - y_d|".into(),
            series: err,
            distinct: true,
        },
    ];
    plot_panels(
        &dir.join("flight_circle.svg"),
        &format!("{}: circle reference", info.name),
        &panels,
    )
    .map_err(|e| e.to_string())
}

/// Case 3 under a 10 % modelling error over 40 s, with and without integral action.
fn integral(model: &dyn Model, dir: &Path, base: &Config) -> Result<(), String> {
    let info = model.info();
    let runs: Vec<(bool, Run)> = [false, true]
        .iter()
        .map(|&on| {
            with(model, base, |c| {
                c.case = Case::TwoStage;
                c.model_error(10.0);
                c.integral = on;
                c.t_end = c.t_end.max(40.0);
            })
            .map(|r| (on, r))
        })
        .collect::<Result<_, _>>()?;
    let panels = (0..info.output_names.len())
        .filter(|&i| runs[0].1.y_ref[i] != runs[0].1.y[0][i])
        .map(|i| Panel {
            title: info.output_names[i].to_string(),
            y_label: info.output_names[i].to_string(),
            distinct: true,
            series: runs
                .iter()
                .map(|(on, r)| {
                    let name = if *on {
                        "with integral action"
                    } else {
                        "paper's weights"
                    };
                    (name.to_string(), series(r, |y, _| y[i]))
                })
                .chain([("reference".to_string(), series(&runs[0].1, |_, d| d[i]))])
                .collect(),
        })
        .collect::<Vec<_>>();
    plot_panels(
        &dir.join("flight_integral.svg"),
        &format!("{}: case 3 with a 10 % modelling error", info.name),
        &panels,
    )
    .map_err(|e| e.to_string())
}

/// Groups of actuator inputs and states by name prefix (trailing digits and `_cmd` dropped): the tri-rotor's motors and servos.
fn groups(info: &feedlin_model::ModelInfo) -> Vec<String> {
    let mut g: Vec<String> = Vec::new();
    for n in info
        .actuator_input_names
        .iter()
        .chain(info.actuator_state_names)
    {
        let p = n
            .trim_end_matches("_cmd")
            .trim_end_matches(|c: char| c.is_ascii_digit())
            .to_string();
        if !g.contains(&p) {
            g.push(p);
        }
    }
    g
}

/// The spec's limits with group k's bounds (magnitudes and slew rates) multiplied by `scale[k]`.
fn scaled(info: &feedlin_model::ModelInfo, spec: &Limits, scale: &[f64]) -> Limits {
    let gs = groups(info);
    let f = |name: &str| {
        let p = name
            .trim_end_matches("_cmd")
            .trim_end_matches(|c: char| c.is_ascii_digit());
        gs.iter()
            .position(|g| g == p)
            .and_then(|k| scale.get(k))
            .copied()
            .unwrap_or(1.0)
    };
    let mut l = spec.clone();
    for (b, n) in l.input.iter_mut().zip(info.actuator_input_names) {
        *b = (b.0 * f(n), b.1 * f(n));
    }
    for (b, n) in l.state.iter_mut().zip(info.actuator_state_names) {
        *b = (b.0 * f(n), b.1 * f(n));
    }
    // The slew rates scale with the range (a larger actuator of the same speed).
    for (b, n) in l.rate.iter_mut().zip(info.actuator_state_names) {
        *b = (b.0 * f(n), b.1 * f(n));
    }
    l
}

/// Cases 3 and 4 under the spec's limits (outputs and actuator states), and both over scaled limits.
fn limits(model: &dyn Model, dir: &Path, base: &Config, spec: &Limits) -> Result<(), String> {
    let info = model.info();
    let runs: Vec<Run> = [Case::TwoStage, Case::Classical]
        .iter()
        .map(|&case| {
            with(model, base, |c| {
                c.case = case;
                c.limits = spec.clone();
            })
        })
        .collect::<Result<_, _>>()?;
    let mut panels: Vec<Panel> = (0..info.output_names.len())
        .map(|i| Panel {
            title: info.output_names[i].to_string(),
            y_label: info.output_names[i].to_string(),
            distinct: true,
            series: runs
                .iter()
                .map(|r| (label(r, ""), series(r, |y, _| y[i])))
                .collect(),
        })
        .collect();
    for (j, n) in info.actuator_state_names.iter().enumerate() {
        panels.push(Panel {
            title: format!("{n} (limits {:?})", spec.state[j]),
            y_label: n.to_string(),
            distinct: true,
            series: runs
                .iter()
                .map(|r| {
                    (
                        label(r, ""),
                        r.t.iter().zip(&r.xa).map(|(t, x)| (*t, x[j])).collect(),
                    )
                })
                .collect(),
        });
    }
    plot_panels(
        &dir.join("flight_limits.svg"),
        &format!(
            "{}: cases 3 and 4 under the spec's actuator limits",
            info.name
        ),
        &panels,
    )
    .map_err(|e| e.to_string())?;
    let gs = groups(info);
    for case in [Case::TwoStage, Case::Classical] {
        let cells = grid(
            model,
            base,
            &LIMIT_SCALES,
            &LIMIT_SCALES,
            &format!("limits case {case}"),
            &|c, a, b| {
                c.case = case;
                c.limits = scaled(info, spec, &[a, b]);
                Ok(())
            },
            &Silent,
        )?;
        let g = Grid {
            stem: format!("sweep_limits_case{case}"),
            title: format!("{}: case {case} over scaled actuator limits", info.name),
            x_label: format!("factor on the {}* limits", gs[0]),
            y_label: format!(
                "factor on the {}* limits",
                gs.get(1).cloned().unwrap_or_default()
            ),
            case,
            xs: LIMIT_SCALES.to_vec(),
            ys: LIMIT_SCALES.to_vec(),
            cells,
        };
        write(dir, &g, base.t_end, "svg")?;
    }
    Ok(())
}
