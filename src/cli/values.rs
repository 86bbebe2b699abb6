//! Typed values of the command line: positive finite numbers, percentages, `NAME=VALUE` pairs, lists, non-empty folders, and the enums of `--controller`, `--integrator` and `--format`.
//! clap reports a value these parsers refuse as a usage error (exit 2) naming the flag.

use crate::sim::outer::ControllerKind;
use crate::sim::{Case, Integrator};
use std::path::PathBuf;

fn number(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{}` is not a number", clip(s)))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{}` is not finite", clip(s)))
    }
}

/// The text of a value for a message, cut to 40 characters (a 301-digit number or a pasted file does not fill the terminal).
pub fn clip(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        format!(
            "{}... ({} characters)",
            s.chars().take(24).collect::<String>(),
            s.chars().count()
        )
    }
}

/// The paper's case, 1 to 4.
pub fn case(s: &str) -> Result<Case, String> {
    match s.trim() {
        "1" => Ok(Case::PlantOnly),
        "2" => Ok(Case::ActuatorsIgnored),
        "3" => Ok(Case::TwoStage),
        "4" => Ok(Case::Classical),
        _ => Err(
            "the case is 1, 2, 3 or 4 (plant alone, actuators ignored, two-stage, classical)"
                .into(),
        ),
    }
}

/// A number for a message: plain in the everyday range, in exponent form outside it.
pub fn short(v: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) {
        let s = format!("{v}");
        if s.len() <= 10 {
            s
        } else {
            trim(format!("{v:.6}"))
        }
    } else {
        let s = format!("{v:e}");
        if s.len() <= 10 {
            s
        } else {
            let (m, e) = format!("{v:.4e}")
                .split_once('e')
                .map(|(m, e)| (m.to_string(), e.to_string()))
                .unwrap_or_default();
            format!("{}e{e}", trim(m))
        }
    }
}

/// A finite number above zero (times, steps, gains).
pub fn positive(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be positive"))
    }
}

/// A positive number at most `hi` (a rate or gain beyond which RK4 at any sensible step, or the loop-shaping design, breaks down).
fn positive_up_to(s: &str, hi: f64, what: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v <= hi {
        Ok(v)
    } else {
        Err(format!(
            "`{}` is above {hi:e}, the largest {what} accepted",
            short(v)
        ))
    }
}

/// Largest crossover frequency `--wc` accepts [rad/s].
pub const MAX_CROSSOVER: f64 = 1e6;
/// Largest inner gain `--c` and command-filter frequency `--filter-wn` [1/s, rad/s].
pub const MAX_RATE: f64 = 1e6;
/// The range of `--filter-tau` [s].
pub const FILTER_TAU_RANGE: (f64, f64) = (1e-6, 1e3);
/// Largest damping ratio `--filter-zeta`.
pub const MAX_ZETA: f64 = 1e3;
/// Largest `--model-error` [%].
pub const MAX_MODEL_ERROR: f64 = 1e3;
/// Largest magnitude of a `--param` value.
pub const MAX_PARAM: f64 = 1e12;
/// Largest magnitude of an `--initial` or `--target` value: the absolute state limit a run stops at (diverged).
pub const STATE_LIMIT: f64 = 1e4;
/// `--disperse-params` stays below this [%]: at 50 % a factor of zero is only two standard deviations away (2.3 % of draws).
pub const MAX_DISPERSE_PCT: f64 = 50.0;

/// `--wc`: a crossover in (0, 1e6] rad/s.
pub fn crossover(s: &str) -> Result<f64, String> {
    positive_up_to(s, MAX_CROSSOVER, "crossover [rad/s]")
}

/// `--c` and `--filter-wn`: a rate in (0, 1e6].
pub fn rate(s: &str) -> Result<f64, String> {
    positive_up_to(s, MAX_RATE, "value")
}

/// `--filter-zeta`: a damping ratio in (0, 1e3].
pub fn damping(s: &str) -> Result<f64, String> {
    positive_up_to(s, MAX_ZETA, "damping ratio")
}

/// `--filter-tau`: a time constant in [1e-6, 1e3] s.
pub fn time_constant(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    let (lo, hi) = FILTER_TAU_RANGE;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "`{}` is outside the range of time constants, [{lo:e}, {hi:e}] s",
            short(v)
        ))
    }
}

/// `--disperse-params`: a percentage in (0, 50).
pub fn disperse_pct(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v < MAX_DISPERSE_PCT {
        Ok(v)
    } else {
        Err(format!("`{}` must be below {MAX_DISPERSE_PCT} (the factor is a normal of mean 1 and sd PCT/100, truncated at 0: at 50 % or more a non-positive factor is drawn too often for the truncation to be a small correction)", short(v)))
    }
}

/// A finite percentage in (-100, 1000] (a parameter scale factor 1 + pct/100 that stays positive and sane).
pub fn percent(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v <= -100.0 {
        Err(format!("`{s}` must be above -100 (the controller's parameters become the plant's times 1 + PCT/100)"))
    } else if v > MAX_MODEL_ERROR {
        Err(format!("`{}` is beyond {MAX_MODEL_ERROR} % (the controller's parameters become the plant's times 1 + PCT/100)", short(v)))
    } else {
        Ok(v)
    }
}

/// `NAME=VALUE` with a finite value of magnitude at most 1e12; the name is checked against the model later.
pub fn param(s: &str) -> Result<(String, f64), String> {
    let (n, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
    if n.trim().is_empty() {
        return Err(format!("`{s}` has no parameter name"));
    }
    let v = number(v)?;
    if v.abs() > MAX_PARAM {
        return Err(format!(
            "`{}={}`: a parameter's magnitude must be at most {MAX_PARAM:e}",
            n.trim(),
            short(v)
        ));
    }
    Ok((n.trim().to_string(), v))
}

/// `NAME=VALUE` of a state or output, with a finite value of magnitude at most the state limit 1e4; the name is checked against the model later.
pub fn named_value(s: &str) -> Result<(String, f64), String> {
    let (n, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
    if n.trim().is_empty() {
        return Err(format!("`{s}` has no name before `=`"));
    }
    let v = number(v)?;
    if v.abs() > STATE_LIMIT {
        return Err(format!(
            "`{}={}`: the magnitude must be at most {STATE_LIMIT:e}, the absolute state limit at which a run counts as diverged",
            n.trim(),
            short(v)
        ));
    }
    Ok((n.trim().to_string(), v))
}

/// A folder that is not the empty string (which would silently mean the current folder).
pub fn out_dir(s: &str) -> Result<PathBuf, String> {
    if s.is_empty() {
        Err("the folder must not be empty (use `.` for the current folder)".into())
    } else {
        Ok(PathBuf::from(s))
    }
}

/// `--controller`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Controller {
    /// Glover-McFarlane loop shaping per channel (the paper's choice)
    Lsdp,
    /// LQR state feedback on the normal-form coordinates (Butterworth poles of radius wc)
    Lqr,
    /// Pole placement on the normal-form coordinates (all poles at -wc)
    Place,
}

impl From<Controller> for ControllerKind {
    fn from(c: Controller) -> ControllerKind {
        match c {
            Controller::Lsdp => ControllerKind::Lsdp,
            Controller::Lqr => ControllerKind::Lqr,
            Controller::Place => ControllerKind::Place,
        }
    }
}

/// The flag value of a controller kind (for the run record's command line).
pub fn controller_name(c: ControllerKind) -> &'static str {
    match c {
        ControllerKind::Lsdp => "lsdp",
        ControllerKind::Lqr => "lqr",
        ControllerKind::Place => "place",
    }
}

/// `--integrator`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum IntegratorArg {
    /// Fixed-step classical Runge-Kutta with --dt
    Rk4,
    /// Adaptive Dormand-Prince 5(4), relative tolerance 1e-8
    Dp45,
}

impl From<IntegratorArg> for Integrator {
    fn from(i: IntegratorArg) -> Integrator {
        match i {
            IntegratorArg::Rk4 => Integrator::Rk4,
            IntegratorArg::Dp45 => Integrator::Dp45 { rtol: 1e-8 },
        }
    }
}

/// `--format` of figures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Scalable vector graphics (text in the viewer's font)
    Svg,
    /// Bitmap, text drawn with the embedded DejaVu Sans font
    Png,
}

impl Format {
    /// File extension.
    pub fn ext(self) -> &'static str {
        match self {
            Format::Svg => "svg",
            Format::Png => "png",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numeric_flags_refuse_non_finite_zero_and_negative_values() {
        for bad in ["nan", "inf", "-inf", "0", "-1", "1e400", "x", ""] {
            assert!(positive(bad).is_err(), "{bad} accepted");
        }
        assert_eq!(positive("1e-3"), Ok(1e-3));
        for bad in ["nan", "-100", "-150", "inf"] {
            assert!(percent(bad).is_err(), "{bad} accepted");
        }
        assert_eq!(percent("-99.5"), Ok(-99.5));
        assert_eq!(percent("0"), Ok(0.0));
        assert!(param("tau=nan").is_err());
        assert!(param("=1").is_err());
        assert!(param("tau").is_err());
        assert_eq!(param("tau_m=0.02"), Ok(("tau_m".to_string(), 0.02)));
        assert!(out_dir("").is_err());
        for bad in ["0", "5", "2.5", "-1", "x"] {
            assert!(case(bad).is_err(), "{bad} accepted");
        }
        assert_eq!(case("3"), Ok(Case::TwoStage));
        assert_eq!(short(1e-300), "1e-300");
        assert_eq!(short(0.001), "0.001");
        assert_eq!(short(2.0 / 3.0 * 1e6 - 1.0), "666665.666667");
        assert_eq!(short(1.0 / 1e-300), "1e300");
        assert_eq!(short(1.0 / 3.0 * 1e301), "3.3333e300");
        for bad in ["1e300", "1e7"] {
            assert!(crossover(bad).is_err(), "{bad} accepted");
        }
        assert_eq!(crossover("1e6"), Ok(1e6));
        assert!(named_value("theta=1e308").is_err() && named_value("theta=-10001").is_err());
        assert_eq!(named_value("theta=-1e4"), Ok(("theta".to_string(), -1e4)));
        assert!(param("m=1e13").is_err());
        assert!(percent("1001").is_err());
        for bad in ["50", "75", "0", "nan"] {
            assert!(disperse_pct(bad).is_err(), "{bad} accepted");
        }
        assert_eq!(disperse_pct("49.9"), Ok(49.9));
        assert!(time_constant("1e-7").is_err() && time_constant("1e4").is_err());
        assert!(clip(&"1".repeat(301)).len() < 60);
    }
}
