//! `feedlin sweep MODEL --out-dir DIR`: the stability sweeps of [`crate::sim::sweep`] on all cores, with a progress bar when stderr is a terminal, and their run record.

use super::record::{self, Overrides};
use super::simulate::{config, RunOpts};
use super::staging::{Kind, Staging};
use super::{CliError, Models};
use crate::sim::sweep::{sweep, unsupported, Grid, Progress, Silent};
use crate::sim::Case;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use std::io::IsTerminal;
use std::sync::Mutex;

#[derive(clap::Args)]
pub struct SweepArgs {
    /// Model name (see `models`); the sweeps vary the actuator lags tau_m and tau_s
    #[arg(value_name = "MODEL", required_unless_present = "spec")]
    model: Option<String>,
    /// A spec file to load and run in place of MODEL: generated in this process, no compiling (the same located errors as `feedlin-codegen check`, exit 2)
    #[arg(long, value_name = "PATH.toml", conflicts_with = "model")]
    spec: Option<std::path::PathBuf>,
    #[command(flatten)]
    opts: RunOpts,
    /// Instead of the lag sweeps: circle tracking, integral action, actuator-limit and sample-rate figures (tri-rotor style models)
    #[arg(long)]
    flight: bool,
}

/// An indicatif bar per grid.
struct Bar(Mutex<Option<ProgressBar>>);

impl Progress for Bar {
    fn begin(&self, label: &str, total: usize) {
        let bar = ProgressBar::new(total as u64).with_message(label.to_string());
        if let Ok(style) = ProgressStyle::with_template(
            "{msg:>18} [{bar:40}] {pos}/{len} runs, {elapsed} (eta {eta})",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        *self.0.lock().unwrap_or_else(|p| p.into_inner()) = Some(bar);
    }
    fn step(&self) {
        if let Some(b) = self.0.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
            b.inc(1);
        }
    }
    fn end(&self) {
        if let Some(b) = self.0.lock().unwrap_or_else(|p| p.into_inner()).take() {
            b.finish();
        }
    }
}

fn grid_json(g: &Grid) -> Value {
    let cells: Vec<Value> = g
        .cells
        .iter()
        .flatten()
        .map(|c| {
            json!({"x": c.a, "y": c.b, "diverged": c.diverged, "singular": c.singular,
                   "t_diverged": c.t_diverged, "settling_time_s": c.settling})
        })
        .collect();
    json!({"name": g.stem, "title": g.title, "case": g.case.number(), "x_label": g.x_label, "y_label": g.y_label,
           "xs": g.xs, "ys": g.ys, "cells": cells})
}

pub fn run(models: Models, program: &str, a: &SweepArgs) -> Result<(), CliError> {
    let m = super::target(models, a.model.as_deref(), a.spec.as_deref())?;
    if let Some(why) = unsupported(m) {
        return Err(CliError::Usage(why));
    }
    let o = &a.opts;
    let (base, ov): (_, Overrides) = config(m, o, Case::ActuatorsIgnored)?;
    let st = Staging::new(&o.out_dir, Kind::Sweep)?;
    let dir = st.dir().to_path_buf();
    if a.flight {
        crate::sim::flight::figures(m, &dir, &base).map_err(CliError::Failed)?;
        return st.commit();
    }
    let started = std::time::Instant::now();
    let grids = if std::io::stderr().is_terminal() {
        sweep(m, &dir, &base, o.format.ext(), &Bar(Mutex::new(None)))
    } else {
        sweep(m, &dir, &base, o.format.ext(), &Silent)
    }
    .map_err(CliError::Failed)?;
    let runs: usize = grids.iter().map(|g| g.xs.len() * g.ys.len()).sum();
    eprintln!(
        "{runs} runs in {:.1} s on {} threads; wrote {}",
        started.elapsed().as_secs_f64(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        o.out_dir.display()
    );
    let rec = json!({
        "sweep": m.info().name,
        "out": o.out_dir.display().to_string(),
        "config": record::config_json(m, &base, &ov),
        "command": record::command("sweep", m, &base, &ov, None, o.format.ext()),
        "provenance": record::provenance(program, m),
        "grids": grids.iter().map(grid_json).collect::<Vec<_>>(),
        "files": grids.iter().flat_map(|g| [format!("{}.csv", g.stem), format!("{}.{}", g.stem, o.format.ext())]).collect::<Vec<_>>(),
    });
    record::write(&dir.join("summary.json"), &rec)?;
    st.commit()?;
    if o.json {
        println!("{rec}");
    } else {
        println!(
            "{}",
            json!({"sweep": m.info().name, "out": o.out_dir.display().to_string()})
        );
    }
    Ok(())
}
