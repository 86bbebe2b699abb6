//! Typed values of the command line: positive finite numbers, percentages, `NAME=VALUE` pairs, lists, non-empty folders, and the enums of `--controller`, `--integrator` and `--format`.
//! clap reports a value these parsers refuse as a usage error (exit 2) naming the flag.

use crate::sim::outer::ControllerKind;
use crate::sim::{Case, Integrator};
use std::path::PathBuf;

fn number(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not finite"))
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
    if v == 0.0 || (1e-4..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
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

/// A finite percentage above -100 (a parameter scale factor 1 + pct/100 that stays positive).
pub fn percent(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v > -100.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` must be above -100 (the controller's parameters become the plant's times 1 + PCT/100)"))
    }
}

/// `NAME=VALUE` with a finite value; the name is checked against the model later.
pub fn param(s: &str) -> Result<(String, f64), String> {
    let (n, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
    if n.trim().is_empty() {
        return Err(format!("`{s}` has no parameter name"));
    }
    Ok((n.trim().to_string(), number(v)?))
}

/// `NAME=VALUE` of a state or output, with a finite value; the name is checked against the model later.
pub fn named_value(s: &str) -> Result<(String, f64), String> {
    let (n, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not NAME=VALUE"))?;
    if n.trim().is_empty() {
        return Err(format!("`{s}` has no name before `=`"));
    }
    Ok((n.trim().to_string(), number(v)?))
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
    }
}
