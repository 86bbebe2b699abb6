//! `feedlin sweep`: Case 2 stability over a grid of actuator time constants (tau_m, tau_s) and over outer bandwidth and tau_s, and Case 3 over inner gain c and servo lag tau_s, as CSVs and heat maps of the settling time (grey where the run diverged or went singular).

use super::{simulate, Case, Config};
use crate::plot::{plot_heatmap, HeatmapLegend};
use feedlin_model::Model;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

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

/// What a sweep reports as it goes; the CLI draws a progress bar with it, the library itself prints nothing.
pub trait Progress: Sync {
    /// A grid of `total` runs starts.
    fn begin(&self, _label: &str, _total: usize) {}
    /// One run of the current grid finished (called from worker threads).
    fn step(&self) {}
    /// The current grid is done.
    fn end(&self) {}
}

/// Reports nothing.
pub struct Silent;
impl Progress for Silent {}

/// Runs `base` over `xs` x `ys` on all cores, with `set(cfg, x, y)` applying a grid point; `cells[j][i]` is the run at `(xs[i], ys[j])` whatever the thread order.
/// The runtime holds no global state (symbolica is not involved at run time), so runs are independent and each thread pulls the next grid index from a shared counter.
pub fn grid(
    model: &dyn Model,
    base: &Config,
    xs: &[f64],
    ys: &[f64],
    label: &str,
    set: &(dyn Fn(&mut Config, f64, f64) -> Result<(), String> + Sync),
    progress: &dyn Progress,
) -> Result<Vec<Vec<Cell>>, String> {
    let total = xs.len() * ys.len();
    let points: Vec<(f64, f64)> = ys
        .iter()
        .flat_map(|&y| xs.iter().map(move |&x| (x, y)))
        .collect();
    let next = AtomicUsize::new(0);
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(total.max(1));
    progress.begin(label, total);
    let run_one = |k: usize| -> Result<Cell, String> {
        let (x, y) = points[k];
        let mut cfg = base.clone();
        set(&mut cfg, x, y)?;
        let s = simulate(model, &cfg)?.summary;
        progress.step();
        Ok(Cell {
            a: x,
            b: y,
            diverged: s.diverged,
            singular: s.singular,
            t_diverged: s.t_diverged,
            settling: s.settling_time_s,
        })
    };
    let mut results: Vec<(usize, Result<Cell, String>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= total {
                            break mine;
                        }
                        mine.push((k, run_one(k)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    progress.end();
    results.sort_by_key(|(k, _)| *k);
    let cells = results
        .into_iter()
        .map(|(_, c)| c)
        .collect::<Result<Vec<Cell>, String>>()?;
    Ok(cells.chunks(xs.len().max(1)).map(|r| r.to_vec()).collect())
}

/// One finished sweep: its axes and cells, and the file stem of its CSV and heat map.
#[derive(Clone, Debug)]
pub struct Grid {
    /// File stem, e.g. `sweep_case2_tau`.
    pub stem: String,
    pub title: String,
    /// Axis labels with units.
    pub x_label: String,
    pub y_label: String,
    /// Which case every run of this grid simulated.
    pub case: Case,
    pub xs: Vec<f64>,
    pub ys: Vec<f64>,
    /// `cells[j][i]` at `(xs[i], ys[j])`.
    pub cells: Vec<Vec<Cell>>,
}

/// Writes `STEM.csv` and the heat map `STEM.EXT` (`ext` is `svg` or `png`) of one grid.
pub(crate) fn write(dir: &Path, g: &Grid, t_end: f64, ext: &str) -> Result<(), String> {
    let mut s = format!(
        "{},{},diverged,singular,t_diverged [s],settling_time [s]\n",
        g.x_label, g.y_label
    );
    let opt = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    for c in g.cells.iter().flatten() {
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
    let csv = dir.join(format!("{}.csv", g.stem));
    std::fs::write(&csv, s).map_err(|e| format!("{}: {e}", csv.display()))?;
    let values: Vec<Vec<Option<f64>>> = g
        .cells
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
        &dir.join(format!("{}.{ext}", g.stem)),
        &g.title,
        &g.x_label,
        &g.y_label,
        &g.xs,
        &g.ys,
        &values,
        &HeatmapLegend {
            value_label: "settling time [s] (end time: not settled)",
            missing_label: "diverged or singular",
        },
    )
    .map_err(|e| e.to_string())
}

/// Parameters the sweeps vary: the actuator lags of the tri-rotor's motors and servos.
pub const SWEPT_PARAMS: [&str; 2] = ["tau_m", "tau_s"];

/// Why a model cannot be swept, if it cannot: the sweeps need actuators with the lag parameters of [`SWEPT_PARAMS`] and a reference map (Case 3).
pub fn unsupported(model: &dyn Model) -> Option<String> {
    let info = model.info();
    let missing: Vec<&str> = SWEPT_PARAMS
        .iter()
        .copied()
        .filter(|p| !info.param_names.contains(p))
        .collect();
    if !info.has_actuators || !info.has_reference || !missing.is_empty() {
        return Some(format!(
            "the sweeps vary the actuator lags {} in Cases 2 and 3; model {} {}",
            SWEPT_PARAMS.join(" and "),
            info.name,
            if !info.has_actuators {
                "has no actuators".to_string()
            } else if !info.has_reference {
                "has no [actuators.reference] map (Case 3)".to_string()
            } else {
                format!("has no parameter {}", missing.join(" or "))
            }
        ));
    }
    None
}

/// How one point of a sweep edits the configuration.
type SetPoint<'a> = dyn Fn(&mut Config, f64, f64) -> Result<(), String> + Sync + 'a;

/// One sweep of the module doc: file stem, title, axis labels, progress label, the case's configuration, the axes and how a point edits the configuration.
struct SweepSpec<'a> {
    stem: &'static str,
    title: &'static str,
    labels: (&'static str, &'static str),
    progress_label: &'static str,
    cfg: Config,
    xs: &'a [f64],
    ys: &'a [f64],
    set: Box<SetPoint<'a>>,
}

/// The sweeps of the module doc into `dir`, figures as `ext` (`svg` or `png`); returns the grids in a fixed order.
pub fn sweep(
    model: &dyn Model,
    dir: &Path,
    base: &Config,
    ext: &str,
    progress: &dyn Progress,
) -> Result<Vec<Grid>, String> {
    if let Some(why) = unsupported(model) {
        return Err(why);
    }
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let taus = [0.01, 0.02, 0.04, 0.06, 0.08, 0.10, 0.12];
    // Case 2 against the outer bandwidth: every channel's crossover scaled by a factor, with the servo lag varied and the motor lag at its default.
    let scales = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0];
    let wc0 = base.wc.clone().unwrap_or_else(|| super::default_wc(model));
    let gains = [5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 400.0];
    let with_case = |case| {
        let mut c = base.clone();
        c.case = case;
        c
    };
    let specs = [
        SweepSpec {
            stem: "sweep_case2_tau",
            title: "Case 2 (actuators ignored): settling time over actuator lags",
            labels: ("tau_m [s]", "tau_s [s]"),
            progress_label: "case 2",
            cfg: with_case(Case::ActuatorsIgnored),
            xs: &taus,
            ys: &taus,
            set: Box::new(|cfg: &mut Config, tm, ts| {
                cfg.set_param(model, "tau_m", tm)?;
                cfg.set_param(model, "tau_s", ts)
            }),
        },
        SweepSpec {
            stem: "sweep_case2_bandwidth",
            title: "Case 2 (actuators ignored): settling time over outer bandwidth and servo lag",
            labels: ("crossover scale (x default wc)", "tau_s [s]"),
            progress_label: "case 2 bandwidth",
            cfg: with_case(Case::ActuatorsIgnored),
            xs: &scales,
            ys: &taus,
            set: Box::new(|cfg: &mut Config, k, ts| {
                cfg.wc = Some(wc0.iter().map(|w| w * k).collect());
                cfg.set_param(model, "tau_s", ts)
            }),
        },
        SweepSpec {
            stem: "sweep_case3_gain",
            title: "Case 3 (two-stage): settling time over inner gain and servo lag",
            labels: ("inner gain c", "tau_s [s]"),
            progress_label: "case 3",
            cfg: with_case(Case::TwoStage),
            xs: &gains,
            ys: &taus,
            set: Box::new(|cfg: &mut Config, c, ts| {
                cfg.inner_gain = c;
                cfg.set_param(model, "tau_s", ts)
            }),
        },
    ];
    let mut grids = Vec::new();
    for sp in &specs {
        let cells = grid(
            model,
            &sp.cfg,
            sp.xs,
            sp.ys,
            sp.progress_label,
            &*sp.set,
            progress,
        )?;
        let g = Grid {
            stem: sp.stem.into(),
            title: sp.title.into(),
            x_label: sp.labels.0.into(),
            y_label: sp.labels.1.into(),
            case: sp.cfg.case,
            xs: sp.xs.to_vec(),
            ys: sp.ys.to_vec(),
            cells,
        };
        write(dir, &g, sp.cfg.t_end, ext)?;
        grids.push(g);
    }
    Ok(grids)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    struct Count(AtomicUsize, AtomicUsize);
    impl Progress for Count {
        fn begin(&self, _: &str, total: usize) {
            self.0.store(total, Ordering::SeqCst);
        }
        fn step(&self) {
            self.1.fetch_add(1, Ordering::SeqCst);
        }
    }

    #[test]
    fn parallel_grid_keeps_row_major_order_and_reports_every_run() {
        let m = crate::find("trirotor").unwrap();
        let mut base = Config::new(m, Case::ActuatorsIgnored);
        base.t_end = 0.2;
        let xs = [0.02, 0.05, 0.1];
        let ys = [0.03, 0.08];
        let count = Count(AtomicUsize::new(0), AtomicUsize::new(0));
        let set = |cfg: &mut Config, tm: f64, ts: f64| {
            cfg.set_param(m, "tau_m", tm)?;
            cfg.set_param(m, "tau_s", ts)
        };
        let cells = grid(m, &base, &xs, &ys, "t", &set, &count).unwrap();
        assert_eq!(count.0.load(Ordering::SeqCst), 6);
        assert_eq!(count.1.load(Ordering::SeqCst), 6);
        for (j, row) in cells.iter().enumerate() {
            for (i, c) in row.iter().enumerate() {
                assert_eq!((c.a, c.b), (xs[i], ys[j]));
                // The same point run alone gives the same result: order and threads do not matter.
                let mut cfg = base.clone();
                set(&mut cfg, xs[i], ys[j]).unwrap();
                let s = simulate(m, &cfg).unwrap().summary;
                assert_eq!((c.diverged, c.settling), (s.diverged, s.settling_time_s));
            }
        }
    }

    #[test]
    fn models_without_the_swept_lags_are_refused_with_the_reason() {
        let m = crate::find("two_link_arm").unwrap();
        let why = unsupported(m).unwrap();
        assert!(why.contains("has no actuators"), "{why}");
        assert!(unsupported(crate::find("trirotor").unwrap()).is_none());
    }
}
