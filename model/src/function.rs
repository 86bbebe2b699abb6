//! Typed names of generated functions, their arguments and the finite-difference relations between them.

/// Which linearisation a per-system function belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum System {
    /// The plant alone: x' = f(x) + G(x) u.
    Plant,
    /// Plant plus actuators, X = [x; x_a] (the classical, one-step method).
    Full,
    /// The actuator subsystem alone (the inner loop of the two-stage method).
    Actuator,
}

impl System {
    /// Prefix of the system's functions in a generated module: "", "full_" or "act_".
    pub const fn prefix(self) -> &'static str {
        match self {
            System::Plant => "",
            System::Full => "full_",
            System::Actuator => "act_",
        }
    }
}

/// A generated function of a model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Function {
    /// Drift f(x).
    F,
    /// Input matrix G(x).
    G,
    /// x' = f(x) + G(x) u.
    Xdot,
    /// Outputs y = h(x).
    H,
    /// Normal-form coordinates (outputs and their Lie derivatives below the relative degree).
    T(System),
    /// Drift b = L_f^r h.
    B(System),
    /// Decoupling matrix beta.
    Beta(System),
    /// det beta from its factored form.
    DetBeta(System),
    /// The law u = beta^-1 (v - b).
    Law(System),
    /// alpha = -beta^-1 b.
    Alpha(System),
    /// Scale-free singularity margin of beta.
    SingularityMargin(System),
    /// Directional derivative of b along a state velocity.
    BDot,
    /// Directional derivative of beta along a state velocity.
    BetaDot,
    /// Drive map u = d(x_a).
    Drive,
    /// Actuator drift f_a(x_a).
    Fa,
    /// Actuator input matrix G_a(x_a).
    Ga,
    /// N = d drive / d x_a.
    N,
    /// Drift of plant plus actuators.
    BigF,
    /// Input matrix of plant plus actuators.
    BigG,
    /// C1 of b_f = C1 u + C2.
    C1,
    /// C2 of b_f = C1 u + C2.
    C2,
    /// Reference map y_a,d = reference(u).
    Reference,
    /// d reference / d u.
    ReferenceJacobian,
    /// Measurements y_m = h_m(x) of the spec's `[measurements]` (models that declare them).
    Meas,
    /// H = d h_m / dx (m x n).
    MeasJacobian,
    /// A = d(f + G u)/dx (n x n), the dynamics' state Jacobian an extended Kalman filter propagates its covariance with.
    XdotJacobian,
}

impl Function {
    /// The function's name in a generated module.
    pub const fn name(self) -> &'static str {
        use Function::*;
        use System::*;
        match self {
            F => "f",
            G => "g",
            Xdot => "xdot",
            H => "h",
            T(Plant) => "t",
            T(Full) => "full_t",
            T(Actuator) => "act_t",
            B(Plant) => "b",
            B(Full) => "full_b",
            B(Actuator) => "act_b",
            Beta(Plant) => "beta",
            Beta(Full) => "full_beta",
            Beta(Actuator) => "act_beta",
            DetBeta(Plant) => "det_beta",
            DetBeta(Full) => "full_det_beta",
            DetBeta(Actuator) => "act_det_beta",
            Law(Plant) => "law",
            Law(Full) => "full_law",
            Law(Actuator) => "act_law",
            Alpha(Plant) => "alpha",
            Alpha(Full) => "full_alpha",
            Alpha(Actuator) => "act_alpha",
            SingularityMargin(Plant) => "singularity_margin",
            SingularityMargin(Full) => "full_singularity_margin",
            SingularityMargin(Actuator) => "act_singularity_margin",
            BDot => "b_dot",
            BetaDot => "beta_dot",
            Drive => "drive",
            Fa => "fa",
            Ga => "ga",
            N => "n",
            BigF => "big_f",
            BigG => "big_g",
            C1 => "c1",
            C2 => "c2",
            Reference => "reference",
            ReferenceJacobian => "reference_jacobian",
            Meas => "meas",
            MeasJacobian => "meas_jacobian",
            XdotJacobian => "xdot_jacobian",
        }
    }
}

/// An argument of a generated function (and of [`crate::Args`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arg {
    /// Plant state.
    X,
    /// Actuator state.
    Xa,
    /// Plant input.
    U,
    /// A plant-state velocity.
    Xdot,
    /// Virtual input of a law.
    V,
    /// Parameters.
    P,
    /// The output buffer of a slice-level call (only in [`crate::LawError::WrongLength`]).
    Out,
}

impl Arg {
    /// The argument's name in signatures.
    pub const fn name(self) -> &'static str {
        match self {
            Arg::X => "x",
            Arg::Xa => "xa",
            Arg::U => "u",
            Arg::Xdot => "xdot",
            Arg::V => "v",
            Arg::P => "p",
            Arg::Out => "out",
        }
    }
}

/// The variable a finite-difference relation differentiates with respect to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wrt {
    /// The plant state.
    X,
    /// The actuator state.
    Xa,
    /// Plant then actuator state, [x; x_a].
    XXa,
    /// The plant input.
    U,
}

impl Wrt {
    /// Name for people ("x", "xa", "[x; xa]", "u").
    pub const fn name(self) -> &'static str {
        match self {
            Wrt::X => "x",
            Wrt::Xa => "xa",
            Wrt::XXa => "[x; xa]",
            Wrt::U => "u",
        }
    }
}

/// The direction a finite-difference relation differentiates along.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Along {
    /// The unit vector of coordinate l (a partial derivative).
    Unit(usize),
    /// Column c of another generated function, evaluated at the same point (for example a column of G).
    Column(Function, usize),
    /// The sample's state velocity `xdot`.
    Xdot,
}

/// A finite-difference relation: `target[target_idx] = sum_l d source[source_idx] / d wrt_l * along_l`.
#[derive(Clone, Copy, Debug)]
pub struct Check {
    pub target: Function,
    pub target_idx: usize,
    pub source: Function,
    pub source_idx: usize,
    pub wrt: Wrt,
    pub along: Along,
}
