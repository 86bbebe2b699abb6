//! Sampled-data runs: the whole controller (outer law discretised by exact zero-order hold, u', inner loop, saturation) runs at the sample instants k T_s and its commands are held, while the plant and actuators are integrated in continuous time by RK4.
//!
//! Between two control instants the RK4 steps also stop at every output sample time, so the
//! recorded grid is the same as in continuous runs whatever the sample rate. The outer
//! controller's rate v' that Case 3's u' needs is its continuous-time expression at the sample,
//! C (A x_k + B e), since u' belongs to the same instant.

use super::closed::{Closed, Stop};

/// What ended a sampled run early: the time and the reason.
pub type Early = Option<(f64, Stop)>;

/// Called at each output time with the state; an error stops the run.
pub type Recorder<'a> = dyn FnMut(f64, &[f64]) -> Result<(), Stop> + 'a;

/// Runs `cl` from `s0` with control at `rate` Hz; `record(t, s)` is called at each output time (it may stop the run by returning an error, which is then the caller's to report).
pub fn run(
    cl: &Closed<'_>,
    s0: &[f64],
    rate: f64,
    record: &mut Recorder<'_>,
) -> Result<Early, String> {
    let cfg = cl.cfg;
    if !(rate > 0.0 && rate.is_finite()) {
        return Err(format!("sample rate {rate} must be positive"));
    }
    let ts = 1.0 / rate;
    let mut s = s0.to_vec();
    let len = cl.n + if cl.uses_actuators() { cl.na } else { 0 };
    let mut st = Stepper::new(s.len());
    let n_out = (cfg.t_end / cfg.output_dt + 1e-9).floor() as usize;
    let out_time = |j: usize| j as f64 * cfg.output_dt;
    let mut next_out = 0;
    let is_out = |j: usize, t: f64| j <= n_out && (out_time(j) - t).abs() < 1e-9;
    for k in 0.. {
        let tk = k as f64 * ts;
        {
            let mut b = cl.buf.borrow_mut();
            if let Err(e) = cl.control(tk, &s, &mut b) {
                return Ok(Some((tk, e)));
            }
            cl.discrete_update(&mut s, ts, &mut b);
        }
        if is_out(next_out, tk) {
            if let Err(e) = record(tk, &s) {
                return Ok(Some((tk, e)));
            }
            next_out += 1;
        }
        let t_next = ((k + 1) as f64 * ts).min(cfg.t_end);
        // Integrate with the held commands, stopping at the output times inside (tk, t_next].
        let mut ta = tk;
        while ta < t_next - 1e-12 {
            let tb = if next_out <= n_out && out_time(next_out) < t_next - 1e-9 {
                out_time(next_out)
            } else {
                t_next
            };
            if let Err((t, e)) = st.advance(cl, &mut s[..len], ta, tb, cfg.dt) {
                return Ok(Some((t, e)));
            }
            if is_out(next_out, tb) {
                if let Err(e) = record(tb, &s) {
                    return Ok(Some((tb, e)));
                }
                next_out += 1;
            }
            ta = tb;
        }
        if t_next >= cfg.t_end - 1e-12 {
            break;
        }
    }
    Ok(None)
}

/// RK4 on the plant and actuator states with the commands held in the closed loop's buffers.
pub(super) struct Stepper {
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
}

impl Stepper {
    pub(super) fn new(len: usize) -> Stepper {
        Stepper {
            k: std::array::from_fn(|_| vec![0.0; len]),
            tmp: vec![0.0; len],
        }
    }

    /// From ta to tb in equal steps of at most dt; stops at a law failure, a non-finite state or one above 1e12.
    pub(super) fn advance(
        &mut self,
        cl: &Closed<'_>,
        x: &mut [f64],
        ta: f64,
        tb: f64,
        dt: f64,
    ) -> Result<(), (f64, Stop)> {
        let n = x.len();
        let steps = (((tb - ta) / dt) - 1e-9).ceil().max(1.0) as usize;
        let h = (tb - ta) / steps as f64;
        let mut b = cl.buf.borrow_mut();
        for j in 0..steps {
            let t = ta + j as f64 * h;
            let [k1, k2, k3, k4] = &mut self.k;
            let fail = |e: Stop| (t, e);
            cl.plant_rate(x, &mut b, false, &mut k1[..n])
                .map_err(fail)?;
            for i in 0..n {
                self.tmp[i] = x[i] + 0.5 * h * k1[i];
            }
            cl.plant_rate(&self.tmp, &mut b, false, &mut k2[..n])
                .map_err(fail)?;
            for i in 0..n {
                self.tmp[i] = x[i] + 0.5 * h * k2[i];
            }
            cl.plant_rate(&self.tmp, &mut b, false, &mut k3[..n])
                .map_err(fail)?;
            for i in 0..n {
                self.tmp[i] = x[i] + h * k3[i];
            }
            cl.plant_rate(&self.tmp, &mut b, false, &mut k4[..n])
                .map_err(fail)?;
            for i in 0..n {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            if x.iter().any(|v| !v.is_finite() || v.abs() > 1e12) {
                return Err((
                    t + h,
                    Stop::Diverged(format!("state overflow at t = {:.3} s", t + h)),
                ));
            }
        }
        Ok(())
    }
}
