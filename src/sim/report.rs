//! Files of a simulation run: the trajectory CSV, the per-case figure (panels like the paper's Figures 3-6, plus every plant state, with the spec's units on the axes) and the four-case comparison figure.

use super::Run;
use crate::plot::{plot_panels, Panel};
use feedlin_model::Model;
use std::fmt::Write as _;
use std::path::Path;

/// The unit of a spec description: its last bracketed part (`"angle [rad]"` gives `rad`).
pub fn unit(description: &str) -> Option<&str> {
    let open = description.rfind('[')?;
    let close = open + description[open..].find(']')?;
    let u = description[open + 1..close].trim();
    (!u.is_empty()).then_some(u)
}

/// Column names with the unit of their description, `phi [rad]`; a name without a description (or a unit) stays bare.
fn with_units(names: &[&str], descriptions: &[&str]) -> Vec<String> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| match descriptions.get(i).and_then(|d| unit(d)) {
            Some(u) => format!("{n} [{u}]"),
            None => n.to_string(),
        })
        .collect()
}

/// CSV columns: t, outputs, plant states, actuator states, plant inputs, actuator commands (names from the model, units from the spec's descriptions where the model carries them: plant and actuator states and plant inputs), and for references other than the step the reference per output (`ref_NAME`); a case without actuators leaves those columns out.
pub fn csv(model: &dyn Model, run: &Run) -> String {
    let info = model.info();
    let act = run.xa.first().is_some_and(|r| !r.is_empty()) || run.summary.case.uses_actuators();
    let bare = |n: &[&str]| with_units(n, &[]);
    let mut cols: Vec<String> = vec!["t [s]".into()];
    cols.extend(bare(info.output_names));
    cols.extend(with_units(info.state_names, info.state_descriptions));
    if act {
        cols.extend(with_units(
            info.actuator_state_names,
            info.actuator_state_descriptions,
        ));
    }
    cols.extend(with_units(info.input_names, info.input_descriptions));
    if act {
        cols.extend(bare(info.actuator_input_names));
    }
    let moving = run.summary.reference != "step";
    let ref_cols: Vec<String> = info
        .output_names
        .iter()
        .map(|n| format!("ref_{n}"))
        .collect();
    if moving {
        cols.extend(ref_cols);
    }
    let mut s = cols.join(",");
    s.push('\n');
    for k in 0..run.t.len() {
        let mut row = vec![run.t[k]];
        row.extend(&run.y[k]);
        row.extend(&run.x[k]);
        if act {
            row.extend(&run.xa[k]);
        }
        row.extend(&run.u[k]);
        if act {
            row.extend(&run.ua[k]);
        }
        if moving {
            row.extend(&run.y_des[k]);
        }
        let cells: Vec<String> = row.iter().map(|v| format!("{v:.9e}")).collect();
        let _ = writeln!(s, "{}", cells.join(","));
    }
    s
}

fn series(t: &[f64], rows: &[Vec<f64>], i: usize) -> Vec<(f64, f64)> {
    t.iter().zip(rows).map(|(t, r)| (*t, r[i])).collect()
}

/// Leading letters of a name, which group "wm1, wm2" apart from "as1, as2".
fn prefix(name: &str) -> &str {
    name.trim_end_matches(|c: char| c.is_ascii_digit())
}

/// Names grouped by key, in order of first appearance.
fn grouped<K: PartialEq>(keys: impl Iterator<Item = K>) -> Vec<(K, Vec<usize>)> {
    let mut groups: Vec<(K, Vec<usize>)> = Vec::new();
    for (i, k) in keys.enumerate() {
        match groups.iter_mut().find(|(g, _)| *g == k) {
            Some(g) => g.1.push(i),
            None => groups.push((k, vec![i])),
        }
    }
    groups
}

/// `what [unit]`, or `what` for a missing unit.
fn axis(what: &str, unit: Option<&str>) -> String {
    unit.map_or_else(|| what.to_string(), |u| format!("{what} [{u}]"))
}

/// One panel per unit: the series `rows[.][i]` of every index with that unit, the title `title` and the axis `what [unit]`.
fn by_unit(
    run: &Run,
    rows: &[Vec<f64>],
    names: &[&str],
    descriptions: &[&str],
    title: &str,
    what: &str,
) -> Vec<Panel> {
    let units = (0..names.len()).map(|i| descriptions.get(i).and_then(|d| unit(d)));
    grouped(units)
        .into_iter()
        .map(|(u, ids)| Panel {
            distinct: false,
            title: axis(title, u),
            y_label: axis(what, u),
            series: ids
                .iter()
                .map(|&i| (names[i].to_string(), series(&run.t, rows, i)))
                .collect(),
        })
        .collect()
}

/// The output panels: at most three outputs each (tri-rotor: attitude, then position) with their references; an output that is a state carries that state's unit.
fn output_panels(model: &dyn Model, run: &Run) -> Vec<Panel> {
    let info = model.info();
    let of_state = super::internal::output_states(model, info.param_defaults);
    let unit_of = |j: usize| of_state[j].and_then(|i| unit(info.state_descriptions[i]));
    let no = info.output_names.len();
    (0..no)
        .collect::<Vec<_>>()
        .chunks(3)
        .map(|chunk| {
            let mut s: Vec<(String, Vec<(f64, f64)>)> = chunk
                .iter()
                .map(|&i| (info.output_names[i].to_string(), series(&run.t, &run.y, i)))
                .collect();
            for &i in chunk {
                let r = run.y_ref[i];
                let line = if run.summary.reference == "step" {
                    vec![(run.t[0], r), (*run.t.last().unwrap_or(&0.0), r)]
                } else {
                    series(&run.t, &run.y_des, i)
                };
                s.push((format!("{} ref", info.output_names[i]), line));
            }
            let u = unit_of(chunk[0]).filter(|u| chunk.iter().all(|&j| unit_of(j) == Some(*u)));
            Panel {
                distinct: false,
                title: "Outputs".into(),
                y_label: axis("output", u),
                series: s,
            }
        })
        .collect()
}

/// Writes the case figure: the outputs, every plant state (a panel per unit of the spec's descriptions), the actuator states grouped by name prefix (motor speeds, servo angles), and the plant inputs (a panel per unit).
pub fn plot_run(model: &dyn Model, run: &Run, path: &Path, title: &str) -> Result<(), String> {
    let info = model.info();
    if run.t.is_empty() {
        return Err("no samples to plot".into());
    }
    let mut panels = output_panels(model, run);
    panels.extend(by_unit(
        run,
        &run.x,
        info.state_names,
        info.state_descriptions,
        "Plant states",
        "state",
    ));
    if run.xa.first().is_some_and(|r| !r.is_empty()) {
        let names = info.actuator_state_names;
        for (p, ids) in grouped(names.iter().map(|n| prefix(n))) {
            let u = unit(info.actuator_state_descriptions[ids[0]]);
            panels.push(Panel {
                distinct: false,
                title: format!("Actuator states {p}*"),
                y_label: axis(p, u),
                series: ids
                    .iter()
                    .map(|&i| (names[i].to_string(), series(&run.t, &run.xa, i)))
                    .collect(),
            });
        }
    }
    panels.extend(by_unit(
        run,
        &run.u,
        info.input_names,
        info.input_descriptions,
        "Plant inputs",
        "u",
    ));
    plot_panels(path, title, &panels).map_err(|e| e.to_string())
}

/// One panel per output with a line per case that produced samples.
pub fn plot_comparison(model: &dyn Model, runs: &[Run], path: &Path) -> Result<(), String> {
    let info = model.info();
    let panels: Vec<Panel> = (0..info.output_names.len())
        .map(|i| Panel {
            distinct: true,
            title: info.output_names[i].to_string(),
            y_label: info.output_names[i].to_string(),
            series: runs
                .iter()
                .filter(|r| !r.t.is_empty())
                .map(|r| {
                    let mut label = format!("case {}", r.summary.case);
                    if r.summary.diverged {
                        label.push_str(" (diverged)");
                    }
                    (label, series(&r.t, &r.y, i))
                })
                .collect(),
        })
        .collect();
    plot_panels(
        path,
        &format!("{}: outputs of cases 1-4", info.name),
        &panels,
    )
    .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_are_the_last_bracketed_part_of_a_description() {
        assert_eq!(unit("angle [rad]"), Some("rad"));
        assert_eq!(unit("wm1^2 sin(as1) [rad^2/s^2]"), Some("rad^2/s^2"));
        assert_eq!(unit("torque [N m] about [x]"), Some("x"));
        assert_eq!(unit("no unit"), None);
        assert_eq!(unit("empty []"), None);
        assert_eq!(unit("open [rad"), None);
    }

    #[test]
    fn csv_header_carries_state_and_input_units() {
        let m = crate::find("trirotor").unwrap();
        let mut cfg = super::super::Config::new(m, super::super::Case::PlantOnly);
        cfg.t_end = 0.05;
        let run = super::super::simulate(m, &cfg).unwrap();
        let text = csv(m, &run);
        let header = text.lines().next().unwrap();
        assert!(header.starts_with("t [s],out_phi,"), "{header}");
        assert!(
            header.contains(",phi [rad],") && header.contains(",rho1 [rad^2/s^2],"),
            "{header}"
        );
        let cols = header.split(',').count();
        assert!(text.lines().skip(1).all(|l| l.split(',').count() == cols));
    }
}

/// The filter of a run on the estimate ([`super::estimated`]): per plant state, the estimate against the truth with the band
/// estimate +- 3 sigma (`error` false), or the estimation error estimate - truth against +- 3 sigma (`error` true).
pub fn plot_estimate(
    model: &dyn Model,
    run: &Run,
    path: &Path,
    title: &str,
    error: bool,
) -> Result<(), String> {
    let info = model.info();
    let Some(tr) = &run.estimate else {
        return Err("the run has no estimate".into());
    };
    let k = run.t.len().min(tr.x_hat.len());
    if k == 0 {
        return Err("no samples to plot".into());
    }
    let t = &run.t[..k];
    let panels: Vec<Panel> = (0..info.state_names.len())
        .map(|i| {
            let pts = |f: &dyn Fn(usize) -> f64| -> Vec<(f64, f64)> {
                (0..k).map(|j| (t[j], f(j))).collect()
            };
            let (x, xh, sd) = (
                |j: usize| run.x[j][i],
                |j: usize| tr.x_hat[j][i],
                |j: usize| tr.sd[j][i],
            );
            let u = unit(info.state_descriptions[i]);
            let name = info.state_names[i];
            let series = if error {
                vec![
                    (format!("{name} estimate - truth"), pts(&|j| xh(j) - x(j))),
                    ("+3 sigma".to_string(), pts(&|j| 3.0 * sd(j))),
                    ("-3 sigma".to_string(), pts(&|j| -3.0 * sd(j))),
                ]
            } else {
                vec![
                    (format!("{name} truth"), pts(&x)),
                    (format!("{name} estimate"), pts(&xh)),
                    (
                        "estimate +3 sigma".to_string(),
                        pts(&|j| xh(j) + 3.0 * sd(j)),
                    ),
                    (
                        "estimate -3 sigma".to_string(),
                        pts(&|j| xh(j) - 3.0 * sd(j)),
                    ),
                ]
            };
            Panel {
                distinct: true,
                title: if error {
                    format!("{name}: estimation error and its 3-sigma band")
                } else {
                    format!("{name}: estimate against truth, 3-sigma band")
                },
                y_label: axis(if error { "error" } else { name }, u),
                series,
            }
        })
        .collect();
    plot_panels(path, title, &panels).map_err(|e| e.to_string())
}
