//! Files of a simulation run: the trajectory CSV, the per-case figure (panels like the paper's Figures 3-6) and the four-case comparison figure.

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

/// Writes the case figure: outputs in panels of at most three (tri-rotor: attitude, then position), actuator states grouped by name prefix (motor speeds, servo angles), and the plant inputs.
pub fn plot_run(model: &dyn Model, run: &Run, path: &Path, title: &str) -> Result<(), String> {
    let info = model.info();
    if run.t.is_empty() {
        return Err("no samples to plot".into());
    }
    let mut panels = Vec::new();
    let no = info.output_names.len();
    for chunk in (0..no).collect::<Vec<_>>().chunks(3) {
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
        panels.push(Panel {
            distinct: false,
            title: "Outputs".into(),
            y_label: "output".into(),
            series: s,
        });
    }
    if run.xa.first().is_some_and(|r| !r.is_empty()) {
        let mut groups: Vec<(&str, Vec<usize>)> = Vec::new();
        for (i, n) in info.actuator_state_names.iter().enumerate() {
            match groups.iter_mut().find(|(p, _)| *p == prefix(n)) {
                Some(g) => g.1.push(i),
                None => groups.push((prefix(n), vec![i])),
            }
        }
        for (p, ids) in groups {
            panels.push(Panel {
                distinct: false,
                title: format!("Actuator states {p}*"),
                y_label: p.to_string(),
                series: ids
                    .iter()
                    .map(|&i| {
                        (
                            info.actuator_state_names[i].to_string(),
                            series(&run.t, &run.xa, i),
                        )
                    })
                    .collect(),
            });
        }
    }
    panels.push(Panel {
        distinct: false,
        title: "Plant inputs".into(),
        y_label: "u".into(),
        series: (0..info.input_names.len())
            .map(|i| (info.input_names[i].to_string(), series(&run.t, &run.u, i)))
            .collect(),
    });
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
