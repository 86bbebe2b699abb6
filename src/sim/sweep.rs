//! `feedlin sweep`: Case 2 stability over a grid of actuator time constants (tau_m, tau_s) and over outer bandwidth and tau_s, and Case 3 over inner gain c and servo lag tau_s, as CSVs and heat maps of the settling time (grey where the run diverged or went singular).

use super::{simulate, Config};
use crate::plot::{plot_heatmap, HeatmapLegend};
use feedlin_generated::Model;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

/// One grid point.
#[derive(Clone, Debug)]
pub struct Cell {
    pub a: f64,
    pub b: f64,
    pub diverged: bool,
    pub singular: bool,
    pub t_diverged: Option<f64>,
    pub settling: Option<f64>,
}

/// Runs `base` over `xs` x `ys`, with `set(cfg, x, y)` applying a grid point; prints progress on stderr.
pub fn grid(
    model: &dyn Model,
    base: &Config,
    xs: &[f64],
    ys: &[f64],
    label: &str,
    set: &dyn Fn(&mut Config, f64, f64) -> Result<(), String>,
) -> Result<Vec<Vec<Cell>>, String> {
    let total = xs.len() * ys.len();
    let mut done = 0;
    let mut out = Vec::new();
    for &y in ys {
        let mut row = Vec::new();
        for &x in xs {
            let mut cfg = base.clone();
            set(&mut cfg, x, y)?;
            let r = simulate(model, &cfg)?;
            let s = r.summary;
            row.push(Cell {
                a: x,
                b: y,
                diverged: s.diverged,
                singular: s.singular,
                t_diverged: s.t_diverged,
                settling: s.settling_time_s,
            });
            done += 1;
            eprint!("\r{label}: {done}/{total}");
            let _ = std::io::stderr().flush();
        }
        out.push(row);
    }
    eprintln!();
    Ok(out)
}

#[allow(
    clippy::too_many_arguments,
    reason = "one call per sweep, all positional data"
)]
pub(crate) fn write(
    dir: &Path,
    stem: &str,
    t_end: f64,
    title: &str,
    names: (&str, &str),
    xs: &[f64],
    ys: &[f64],
    cells: &[Vec<Cell>],
) -> Result<(), String> {
    let mut s = format!(
        "{},{},diverged,singular,t_diverged,settling_time_s\n",
        names.0, names.1
    );
    let opt = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    for c in cells.iter().flatten() {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{}",
            c.a,
            c.b,
            c.diverged,
            c.singular,
            opt(c.t_diverged),
            opt(c.settling)
        );
    }
    let csv = dir.join(format!("{stem}.csv"));
    std::fs::write(&csv, s).map_err(|e| format!("{}: {e}", csv.display()))?;
    let values: Vec<Vec<Option<f64>>> = cells
        .iter()
        .map(|r| {
            r.iter()
                .map(|c| {
                    // Stable runs that have not settled by the end are drawn at the end time, so grey means unstable (or singular) only.
                    if c.diverged || c.singular {
                        None
                    } else {
                        Some(c.settling.unwrap_or(t_end))
                    }
                })
                .collect()
        })
        .collect();
    plot_heatmap(
        &dir.join(format!("{stem}.svg")),
        title,
        names.0,
        names.1,
        xs,
        ys,
        &values,
        &HeatmapLegend {
            value_label: "settling time [s] (end time: not settled)",
            missing_label: "diverged or singular",
        },
    )
    .map_err(|e| e.to_string())
}

/// The tri-rotor sweeps of the module doc into `dir`.
pub fn sweep(model: &dyn Model, dir: &Path, base: &Config) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let taus: Vec<f64> = vec![0.01, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12];
    let mut c2 = base.clone();
    c2.case = 2;
    let cells = grid(model, &c2, &taus, &taus, "case 2", &|cfg, tm, ts| {
        cfg.set_param(model, "tau_m", tm)?;
        cfg.set_param(model, "tau_s", ts)
    })?;
    write(
        dir,
        "sweep_case2_tau",
        c2.t_end,
        "Case 2 (actuators ignored): settling time over actuator lags",
        ("tau_m [s]", "tau_s [s]"),
        &taus,
        &taus,
        &cells,
    )?;
    // Case 2 against the outer bandwidth: every channel's crossover scaled by a factor, with the servo lag varied and the motor lag at its default.
    let scales: Vec<f64> = vec![0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0];
    let wc0 = base.wc.clone().unwrap_or_else(|| super::default_wc(model));
    let cells = grid(
        model,
        &c2,
        &scales,
        &taus,
        "case 2 bandwidth",
        &|cfg, k, ts| {
            cfg.wc = Some(wc0.iter().map(|w| w * k).collect());
            cfg.set_param(model, "tau_s", ts)
        },
    )?;
    write(
        dir,
        "sweep_case2_bandwidth",
        c2.t_end,
        "Case 2 (actuators ignored): settling time over outer bandwidth and servo lag",
        ("crossover scale (x default wc)", "tau_s [s]"),
        &scales,
        &taus,
        &cells,
    )?;
    let gains: Vec<f64> = vec![5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 400.0];
    let mut c3 = base.clone();
    c3.case = 3;
    let cells = grid(model, &c3, &gains, &taus, "case 3", &|cfg, c, ts| {
        cfg.inner_gain = c;
        cfg.set_param(model, "tau_s", ts)
    })?;
    write(
        dir,
        "sweep_case3_gain",
        c3.t_end,
        "Case 3 (two-stage): settling time over inner gain and servo lag",
        ("inner gain c", "tau_s [s]"),
        &gains,
        &taus,
        &cells,
    )
}
