//! What a run is judged by: the one-line [`Summary`] (DESIGN.md section 4) and the metrics that fill it: how the run ended, settling time, final, tracking and inner-loop errors, the time spent at actuator limits, and the verdict on every state ([`super::internal`]).

use super::closed::Stop;
use super::internal::Internal;
use super::outer::LsdpMargins;
use super::{Case, Config, Run};

/// Settling band: a fraction of each output's reference step.
pub const SETTLING_BAND: f64 = 0.02;

/// One-line summary of a run (DESIGN.md section 4).
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub case: Case,
    pub diverged: bool,
    pub t_diverged: Option<f64>,
    pub settling_time_s: Option<f64>,
    pub final_error: f64,
    pub singular: bool,
    /// Case 3: max over samples from [`INNER_SKIP`] s on of max_j |y_aj - y_dj|.
    pub inner_error_max: Option<f64>,
    /// Why the run ended early, if it did.
    pub message: Option<String>,
    /// Per output channel, the loop-shaping margins of the outer controller (LSDP only).
    pub outer_margins: Vec<Option<LsdpMargins>>,
    /// The reference's name (`step`, `smooth`, `circle`, `figure8` or the CSV path).
    pub reference: String,
    /// Per output, the RMS and the largest |y - y_d(t)| over the samples.
    pub tracking_rms: Vec<f64>,
    pub tracking_max: Vec<f64>,
    /// Per actuator input (by name), the time its command was saturated (sample count times the output spacing); empty without limits.
    pub saturation_time_s: Vec<(String, f64)>,
    /// Per bounded actuator state, the time it sat at a bound.
    pub state_limit_time_s: Vec<(String, f64)>,
    /// Case 3 with the command filter: per actuator output, the time the filter's magnitude or rate bound was active; empty otherwise.
    pub filter_limited_time_s: Vec<(String, f64)>,
    pub integral: bool,
    /// Controller sample rate, None for continuous time.
    pub sample_rate_hz: Option<f64>,
    /// No state diverged or left its bound, and none that is not an output still grows at the end ([`super::internal`]).
    pub internal_stable: bool,
    /// Per plant state (by name), the largest |value| over the run.
    pub state_max_abs: Vec<(String, f64)>,
    /// Per actuator state, the same (cases 2-4; empty in case 1).
    pub actuator_state_max_abs: Vec<(String, f64)>,
    /// Whether the reference is an equilibrium of the plant ([`super::equilibrium`]): true where one was found, None (JSON null)
    /// where the search found none; false is kept for a proof that none exists, which the search does not give.
    pub reference_reachable: Option<bool>,
    /// Plant states that integrate an output (a motor's angle under a speed output), with what they integrate: they drift as the
    /// reference asks and are exempt from the bound and the growth test ([`super::internal::Role::Integrates`]).
    pub integrating_states: Vec<(String, String)>,
    /// The outer loop's crossover per output [rad/s]: `--wc`, else the defaults ([`super::default_wc`]).
    pub crossover: Vec<f64>,
    /// Runs closed on the estimate: the filter's errors and consistency ([`super::estimated`]).
    pub estimation: Option<super::estimated::EstimationSummary>,
}

/// Case 3's inner-error metric skips the first 0.05 s: the scenario starts the actuators at trim, not at y_d(0), and that initial mismatch is the same whatever c is; after 0.05 s the metric shows how far it has decayed (as exp(-c t)) plus the tracking lag.
pub const INNER_SKIP: f64 = 0.05;

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

impl Summary {
    pub fn json(&self) -> serde_json::Value {
        let named = |list: &[(String, f64)]| {
            serde_json::Value::Object(
                list.iter()
                    .map(|(n, v)| (n.clone(), finite_or_null(*v)))
                    .collect(),
            )
        };
        let mut j = serde_json::json!({
            "case": self.case.number(),
            "diverged": self.diverged,
            "t_diverged": self.t_diverged,
            "settling_time_s": self.settling_time_s,
            "final_error": finite_or_null(self.final_error),
            "singular": self.singular,
            "inner_error_max": self.inner_error_max,
            "outer_gamma_min": self.outer_margins.iter().map(|m| m.map(|m| m.gamma_min)).collect::<Vec<_>>(),
            "outer_epsilon_max": self.outer_margins.iter().map(|m| m.map(|m| m.epsilon_max)).collect::<Vec<_>>(),
            "reference": self.reference,
            "tracking_rms": self.tracking_rms.iter().map(|v| finite_or_null(*v)).collect::<Vec<_>>(),
            "tracking_max": self.tracking_max.iter().map(|v| finite_or_null(*v)).collect::<Vec<_>>(),
            "saturation_time_s": named(&self.saturation_time_s),
            "state_limit_time_s": named(&self.state_limit_time_s),
            "integral": self.integral,
            "sample_rate_hz": self.sample_rate_hz,
            "internal_stable": self.internal_stable,
            "state_max_abs": named(&self.state_max_abs),
            "actuator_state_max_abs": named(&self.actuator_state_max_abs),
            "reference_reachable": self.reference_reachable,
            "crossover": self.crossover,
        });
        // Only where a state integrates an output, so every other summary keeps its keys.
        if !self.integrating_states.is_empty() {
            j["integrating_states"] = serde_json::Value::Object(
                self.integrating_states
                    .iter()
                    .map(|(n, w)| (n.clone(), serde_json::json!(w)))
                    .collect(),
            );
        }
        // Only runs on the estimate carry it, so every other summary keeps its keys.
        if let Some(e) = &self.estimation {
            j["estimation"] = e.json();
        }
        // Only where the limits-aware law ran, so every other summary keeps its keys.
        if !self.filter_limited_time_s.is_empty() {
            j["filter_limited_time_s"] = named(&self.filter_limited_time_s);
        }
        j
    }
}

impl Summary {
    /// The summary of a run that has not started: the settings it reports, every metric empty.
    pub(super) fn new(cfg: &Config, outer_margins: Vec<Option<LsdpMargins>>) -> Summary {
        Summary {
            case: cfg.case,
            diverged: false,
            t_diverged: None,
            settling_time_s: None,
            final_error: f64::NAN,
            singular: false,
            inner_error_max: None,
            message: None,
            outer_margins,
            reference: cfg.reference.name(),
            tracking_rms: vec![],
            tracking_max: vec![],
            saturation_time_s: vec![],
            state_limit_time_s: vec![],
            filter_limited_time_s: vec![],
            integral: cfg.integral,
            sample_rate_hz: cfg.sample_rate,
            internal_stable: true,
            state_max_abs: vec![],
            actuator_state_max_abs: vec![],
            reference_reachable: Some(true),
            integrating_states: vec![],
            crossover: cfg.wc.clone().unwrap_or_default(),
            estimation: None,
        }
    }

    /// Takes the verdict on every state: a state outside its bound makes the run diverged (if nothing stopped it earlier),
    /// and a run that diverged or has a state still growing is not internally stable and never settled.
    pub(super) fn record_internal(
        &mut self,
        v: &Internal,
        state_names: &[&str],
        actuator_names: &[&str],
    ) {
        let named = |names: &[&str], vals: &[f64]| -> Vec<(String, f64)> {
            names
                .iter()
                .zip(vals)
                .map(|(n, v)| (n.to_string(), *v))
                .collect()
        };
        self.state_max_abs = named(state_names, &v.state_max_abs);
        self.actuator_state_max_abs = named(actuator_names, &v.actuator_state_max_abs);
        self.integrating_states = v.integrating.clone();
        if let Some((t, msg)) = &v.escaped {
            if !self.diverged && !self.singular {
                self.diverged = true;
                self.t_diverged = Some(*t);
                self.message = Some(format!("diverged: {msg}"));
            }
        }
        if !v.growing.is_empty() && self.message.is_none() {
            self.message = Some(format!(
                "not internally stable: {} still growing at the end of the run",
                v.growing.join(", ")
            ));
        }
        // A run the law could not complete (singular) shows nothing about the states it did not reach.
        self.internal_stable =
            !self.diverged && !self.singular && v.escaped.is_none() && v.growing.is_empty();
        if !self.internal_stable {
            self.settling_time_s = None;
        }
    }

    /// How the run ended: a singular law or a divergence in the right-hand side (`stop`), or an event of the integrator (`ended`: its time, and what it was when it came from outside the right-hand side, such as an overflow).
    pub(super) fn record_end(
        &mut self,
        stop: Option<&Stop>,
        ended: Option<&(f64, Option<String>)>,
    ) {
        let t_end = ended.map(|e| e.0);
        match (stop, ended) {
            (Some(Stop::Singular(m)), _) => {
                self.singular = true;
                self.message = Some(format!(
                    "control law cannot be evaluated at t = {:.3} s: {m}",
                    t_end.unwrap_or(0.0)
                ));
            }
            (Some(Stop::Diverged(m)), _) => {
                self.diverged = true;
                self.t_diverged = t_end;
                self.message = Some(format!("diverged: {m}"));
            }
            (None, Some((t, kind))) => {
                // Overflow or non-finite state between samples.
                self.diverged = true;
                self.t_diverged = Some(*t);
                let kind = kind.clone().unwrap_or_default();
                self.message = Some(format!("diverged: {kind} at t = {t:.3} s"));
            }
            (None, None) => {}
        }
    }

    /// The error metrics of the recorded samples; `start` gives y and y_d at t = 0 for a run without samples.
    pub(super) fn record_errors(
        &mut self,
        run: &Run,
        ya: &[Vec<f64>],
        start: impl FnOnce() -> Result<(Vec<f64>, Vec<f64>), String>,
    ) -> Result<(), String> {
        // Final error from the last known state; with no samples, from the initial state.
        let (last_y, last_des) = match (run.y.last(), run.y_des.last()) {
            (Some(y), Some(d)) => (y.clone(), d.clone()),
            _ => start()?,
        };
        self.final_error = last_y
            .iter()
            .zip(&last_des)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if !self.diverged && !self.singular {
            self.settling_time_s = settling_time_tracking(&run.t, &run.y, &run.y_des, &run.y_ref);
        }
        (self.tracking_rms, self.tracking_max) = tracking(run);
        if self.case == Case::TwoStage {
            self.inner_error_max = inner_error_max(&run.t, &run.yd, ya);
        }
        Ok(())
    }
}

/// Per output, the RMS and the largest |y - y_d(t)| over the samples.
fn tracking(run: &Run) -> (Vec<f64>, Vec<f64>) {
    let no = run.y_ref.len();
    let k = run.t.len().max(1) as f64;
    let rms = (0..no)
        .map(|i| {
            let ss: f64 = run
                .y
                .iter()
                .zip(&run.y_des)
                .map(|(y, d)| (y[i] - d[i]).powi(2))
                .sum();
            (ss / k).sqrt()
        })
        .collect();
    let max = (0..no)
        .map(|i| {
            run.y
                .iter()
                .zip(&run.y_des)
                .map(|(y, d)| (y[i] - d[i]).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    (rms, max)
}

/// Case 3: the largest inner tracking error max_j |y_aj - y_dj| over the samples from [`INNER_SKIP`] on.
fn inner_error_max(t: &[f64], yd: &[Vec<f64>], ya: &[Vec<f64>]) -> Option<f64> {
    t.iter()
        .zip(yd)
        .zip(ya)
        .filter(|((t, _), _)| **t >= INNER_SKIP)
        .map(|((_, yd), ya)| {
            yd.iter()
                .zip(ya)
                .map(|(d, a)| (a - d).abs())
                .fold(0.0, f64::max)
        })
        .reduce(f64::max)
}

/// Per bounded actuator input or state (by name), the time at a limit: its sample count times the sample spacing.
pub(super) fn limit_times(
    counts: &[usize],
    names: &[&str],
    lims: &[(f64, f64)],
    output_dt: f64,
) -> Vec<(String, f64)> {
    counts
        .iter()
        .zip(names)
        .zip(lims)
        .filter(|(_, (a, b))| a.is_finite() || b.is_finite())
        .map(|((c, n), _)| (n.to_string(), *c as f64 * output_dt))
        .collect()
}

/// [`settling_time`] against a moving reference: the last sample time at which any |y_i - y_d,i(t)| exceeds SETTLING_BAND times output i's step from its start to the final reference (the largest step where an output's is zero); None if outside at the end.
pub fn settling_time_tracking(
    t: &[f64],
    y: &[Vec<f64>],
    y_des: &[Vec<f64>],
    y_ref: &[f64],
) -> Option<f64> {
    let y0 = y.first()?;
    let steps: Vec<f64> = y0.iter().zip(y_ref).map(|(a, b)| (b - a).abs()).collect();
    let largest = steps.iter().fold(0.0f64, |m, s| m.max(*s));
    let band: Vec<f64> = steps
        .iter()
        .map(|&s| SETTLING_BAND * if s > 0.0 { s } else { largest })
        .collect();
    let outside = |k: usize| (0..y_ref.len()).any(|i| (y[k][i] - y_des[k][i]).abs() > band[i]);
    match (0..t.len()).rev().find(|&k| outside(k)) {
        None => Some(t[0]),
        Some(k) if k + 1 == t.len() => None,
        Some(k) => Some(t[k]),
    }
}

/// Last sample time at which any output is outside SETTLING_BAND times its reference step (the step of an output whose reference equals its start is taken as the largest step), or None if it is still outside at the end.
pub fn settling_time(t: &[f64], y: &[Vec<f64>], y_ref: &[f64]) -> Option<f64> {
    let des = vec![y_ref.to_vec(); y.len()];
    settling_time_tracking(t, y, &des, y_ref)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_time_is_last_exit_from_band() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let y = vec![vec![0.0], vec![1.1], vec![0.99], vec![1.0]];
        assert_eq!(settling_time(&t, &y, &[1.0]), Some(1.0));
        let y = vec![vec![0.0], vec![1.1], vec![0.99], vec![0.9]];
        assert_eq!(settling_time(&t, &y, &[1.0]), None);
    }
}
