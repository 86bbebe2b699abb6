"""Type stubs of feedlin's Python package (the extension module feedlin._feedlin, re-exported by feedlin)."""

import os
from typing import Any, Literal, Mapping, Optional, Sequence, TypedDict, Union, final, overload

import numpy as np
import numpy.typing as npt

__all__ = [
    "SINGULARITY_TOLERANCE",
    "FeedlinError",
    "Function",
    "Model",
    "NonFiniteError",
    "SingularError",
    "__version__",
    "load",
    "loads",
    "model",
    "models",
    "SpecError",
]

__version__: str
SINGULARITY_TOLERANCE: float
"""A law refuses a point whose singularity margin is below this (1e-12)."""

_Array = npt.NDArray[np.float64]
_ArrayLike = npt.ArrayLike
_Scalar = Union[float, _Array]
"""A float for one point, an (N,) array for a batch."""
_Refused = Union[bool, npt.NDArray[np.bool_]]
"""on_singular="nan": whether a law refused the point (one bool, or one per row)."""
_Params = Union[None, Mapping[str, float], _ArrayLike]
"""None (the spec's defaults), a dict of overrides by name, or every parameter in spec order (1-D, or one row per point)."""

def models() -> list[str]:
    """The names of the compiled-in models."""

def model(name: str) -> Model:
    """The model of this name (KeyError listing the names when there is none)."""

def load(path: Union[str, "os.PathLike[str]"]) -> Model:
    """The spec file at path, generated now and run as machine code compiled at load time (no rustc), with the API of
    model(name); its file stem is the model's name. SpecError with the located message of `feedlin-codegen check` when the generator refuses it,
    OSError when the file cannot be read."""

def loads(text: str, name: str) -> Model:
    """load() for spec text; messages name it NAME.toml."""

class SpecError(ValueError):
    """The generator refused a spec given to load or loads (the message: PATH:LINE:COL and the reason)."""

class FeedlinError(Exception):
    """Base class of the errors a generated function reports."""
    index: Optional[int]
    function: str

class SingularError(FeedlinError):
    """The decoupling matrix is numerically singular here: the law refuses the point.

    margin: the scale-free singularity margin that fell below SINGULARITY_TOLERANCE; index: the first refused row of a batch
    (None for a single point); function: the function's name."""
    margin: float

class NonFiniteError(FeedlinError):
    """Some entry of b or beta is not finite at this point."""

@final
class Function:
    """A generated function of a model: `m.law(x, v, params=None, *, on_singular="raise", threads=None)`.

    _Array arguments (positional or by name, in `args` order): one point (1-D) or N points as the rows of a 2-D array; then every
    output gains a leading axis of N and row i equals the single call on row i; 1-D arguments are shared by all rows.
    on_singular="raise": SingularError for the first refused point; "nan": refused rows are NaN and the call returns
    (result, refused). threads: at most this many threads for a batch (default: all cores; the GIL is released).
    Arrays of float or integer dtype in any layout; NaN or infinity in an argument, or a wrong width (also in an empty batch), is a
    ValueError naming the argument; None, bool, complex, object or string arrays a TypeError."""
    name: str
    doc: str
    args: list[str]
    shape: Any
    """The shape of one point's value (a tuple of shapes for a b/beta pair)."""
    def __call__(self, *args: _ArrayLike, params: _Params = None, on_singular: Literal["raise", "nan"] = "raise",
                 threads: Optional[int] = None, **kwargs: _ArrayLike) -> Any: ...

class Run(TypedDict):
    """What Model.simulate returns: the trajectory on the 10 ms output grid and the summary."""
    t: _Array
    """(T,) sample times [s]."""
    y: _Array
    """(T, n_outputs) outputs."""
    x: _Array
    """(T, n_states) plant states."""
    xa: _Array
    """(T, n_actuator_states) actuator states ((T, 0) in case 1)."""
    u: _Array
    """(T, n_inputs) plant input applied."""
    ua: _Array
    """(T, n_actuator_inputs) actuator commands ((T, 0) in case 1)."""
    yd: _Array
    """(T, actuator outputs) inner-loop reference of case 3 ((T, 0) otherwise)."""
    y_des: _Array
    """(T, n_outputs) outer reference y_d(t)."""
    y_ref: _Array
    """(n_outputs,) the final reference."""
    x0: _Array
    xa0: _Array
    warnings: list[str]
    summary: dict[str, Any]
    """The one-line JSON summary `feedlin simulate` prints (case, diverged, t_diverged, settling_time_s, final_error, singular,
    internal_stable, state_max_abs, reference_reachable, crossover, ...). final_error is None where the run stopped before its
    first sample. reference_reachable is True where an equilibrium of the plant was found for the reference and None where the
    search found none (not found is not proven absent: never False). crossover: the outer loop's crossover per output [rad/s]
    (`wc`, else the model's defaults). integrating_states (only where some plant state integrates an output, such as a motor's
    angle under a speed output): {state: output it integrates}; those states are exempt from the bound and growth tests."""

@final
class Model:
    """A compiled-in model: names, dimensions, defaults, descriptions and report as attributes; one method per function of its
    table (see `functions`), each on one point or N points as rows; params(**overrides); simulate(case, ...)."""
    name: str
    doc: str
    spec_path: str
    spec_hash: str
    state_names: list[str]
    state_descriptions: list[str]
    input_names: list[str]
    input_descriptions: list[str]
    output_names: list[str]
    actuator_state_names: list[str]
    actuator_state_descriptions: list[str]
    actuator_input_names: list[str]
    actuator_output_names: list[str]
    param_names: list[str]
    param_defaults: dict[str, float]
    n_states: int
    n_inputs: int
    n_outputs: int
    n_actuator_states: int
    n_actuator_inputs: int
    n_params: int
    relative_degrees: list[int]
    full_relative_degrees: list[int]
    actuator_relative_degrees: list[int]
    has_actuators: bool
    zero_dynamics_dim: int
    det_beta_factored: str
    singular_set: str
    undefined_where: str
    full_det_beta_factored: str
    full_singular_set: str
    report: str
    """The generator's report (`feedlin report MODEL`)."""
    report_data: dict[str, Any]
    """The same as a dict (`feedlin report MODEL --json`)."""
    functions: list[str]
    """The function methods this model has: its table's entries, then the b/beta pairs."""
    cases: list[int]
    """The paper's cases (1-4) it can simulate."""

    def params(self, **overrides: float) -> _Array:
        """The parameter vector in spec order: the defaults with overrides by name (KeyError for an unknown name)."""

    def simulate(self, case: int, *, reference: str = "step", integral: bool = False, from_rest: bool = False,
                 controller: Literal["lsdp", "lqr", "place"] = "lsdp", wc: Optional[Sequence[float]] = None,
                 c: Optional[float] = None, filter_tau: Optional[float] = None, dt: Optional[float] = None,
                 integrator: Literal["rk4", "dp45"] = "rk4", t_end: Optional[float] = None,
                 initial: Optional[Mapping[str, float]] = None, target: Optional[Mapping[str, float]] = None,
                 params: Optional[Mapping[str, float]] = None, model_error: Optional[float] = None,
                 sample_rate: Optional[float] = None, limits: bool = False,
                 limits_method: Literal["filter", "saturate"] = "filter", filter_wn: Optional[float] = None,
                 filter_zeta: Optional[float] = None, kernels: Literal["table", "fused"] = "table",
                 estimator: Optional[Literal["ekf"]] = None, measurement_rate: Optional[float] = None,
                 noise_seed: Optional[int] = None, initial_estimate: Optional[Mapping[str, float]] = None) -> Run:
        """The run `feedlin simulate MODEL --case CASE` makes with the same flags (`--reference`, `--integral`, `--from-rest`,
        `--controller`, `--wc`, `--c`, `--filter-tau`, `--dt`, `--integrator`, `--t-end`, `--initial NAME=VALUE`,
        `--target NAME=VALUE`, `--param NAME=VALUE`, `--model-error`, `--sample-rate`, `--limits`, `--limits-method`,
        `--filter-wn`, `--filter-zeta`, `--kernels`, `--estimator`, `--measurement-rate`, `--noise-seed`,
        `--initial-estimate NAME=VALUE`), with the GIL released; with estimator="ekf" the run also has "x_hat" and "x_sd" (the
        filter's estimate and standard deviations on the output grid) and the summary an "estimation" dict;
        the same numbers and summary; no files are written. ValueError naming the keyword for what the CLI refuses as a usage
        error: wc (each), c and filter_wn in (0, 1e6]; filter_zeta in (0, 1e3]; filter_tau in [1e-6, 1e3]; dt, t_end and
        sample_rate positive; model_error in (-100, 1000]; |initial| and |target| values at most 1e4 (the state limit), |params|
        values at most 1e12; every number finite; with rk4 dt at most the 0.01 s output grid and t_end / dt at most 1e7 steps;
        t_end at most 1000 s (1e5 samples); t_end * sample_rate at most 1e7 and the sample period at most t_end. An unknown state
        or output name is a ValueError too, an unknown parameter name a KeyError."""

    def __getattr__(self, name: str) -> Function: ...

    # The function methods (a model has those its `functions` lists; the others raise AttributeError). With a 2-D argument of
    # N rows each result gains a leading axis of N (a _Scalar becomes an (N,) array).
    @overload
    def f(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drift f(x) of x' = f(x) + G(x) u."""
    @overload
    def f(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def g(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Input matrix G(x) (column j multiplies input j)."""
    @overload
    def g(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def xdot(self, x: _ArrayLike, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """State derivative x' = f(x) + G(x) u."""
    @overload
    def xdot(self, x: _ArrayLike, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def h(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Outputs y = h(x)."""
    @overload
    def h(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    # Models with [measurements] only (the extended Kalman filter's functions).
    @overload
    def meas(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Measurements y_m = h_m(x) of the spec's [measurements] (noise-free)."""
    @overload
    def meas(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def meas_jacobian(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """H = d h_m / dx, the measurement Jacobian (one row per measurement, one column per state)."""
    @overload
    def meas_jacobian(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def xdot_jacobian(self, x: _ArrayLike, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """A = d(f + G u)/dx, the state Jacobian of the dynamics at (x, u)."""
    @overload
    def xdot_jacobian(self, x: _ArrayLike, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def t(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Normal-form coordinates of the plant: each output and its Lie derivatives L_F^k h_i, k < r_i (relative degrees [2, 2])."""
    @overload
    def t(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def b(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drift b_i = L_F^(r_i) h_i of the plant, so y^(r) = b + beta u."""
    @overload
    def b(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Decoupling matrix beta_ij = L_(G_j) L_F^(r_i - 1) h_i of the plant."""
    @overload
    def beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def b_beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> tuple[_Array, _Array]:
        """b and beta in one call, returned as (b, beta): Drift b_i = L_F^(r_i) h_i of the plant, so y^(r) = b + beta u."""
    @overload
    def b_beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[tuple[_Array, _Array], _Refused]: ...
    @overload
    def det_beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """determinant of the plant's decoupling matrix."""
    @overload
    def det_beta(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def law(self, x: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """feedback-linearising law u = beta^-1 (v - b)."""
    @overload
    def law(self, x: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def alpha(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """alpha = -beta^-1 b."""
    @overload
    def alpha(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def singularity_margin(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """scale-free singularity margin of beta."""
    @overload
    def singularity_margin(self, x: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def b_dot(self, x: _ArrayLike, xdot: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Directional derivative of b along a state velocity: (db/dx) xdot."""
    @overload
    def b_dot(self, x: _ArrayLike, xdot: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def beta_dot(self, x: _ArrayLike, xdot: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Directional derivative of beta along a state velocity: sum_k (dbeta/dx_k) xdot_k."""
    @overload
    def beta_dot(self, x: _ArrayLike, xdot: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def drive(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drive map: plant inputs u = d(x_a) produced by the actuators."""
    @overload
    def drive(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def fa(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Actuator drift f_a(x_a) of x_a' = f_a(x_a) + G_a(x_a) u_a."""
    @overload
    def fa(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def ga(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Actuator input matrix G_a(x_a)."""
    @overload
    def ga(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def n(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """N = d drive / d x_a (the paper's eq."""
    @overload
    def n(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def big_f(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drift of plant plus actuators, F(x, x_a) = [f(x) + G(x) d(x_a); f_a(x_a)]."""
    @overload
    def big_f(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def big_g(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Input matrix of plant plus actuators, [0; G_a(x_a)]."""
    @overload
    def big_g(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_t(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Normal-form coordinates of the full system (plant plus actuators): each output and its Lie derivatives L_F^k h_i, k < r_i (relative degrees [4, 4])."""
    @overload
    def full_t(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_b(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drift b_i = L_F^(r_i) h_i of the full system (plant plus actuators), so y^(r) = b + beta u."""
    @overload
    def full_b(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Decoupling matrix beta_ij = L_(G_j) L_F^(r_i - 1) h_i of the full system (plant plus actuators)."""
    @overload
    def full_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_b_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> tuple[_Array, _Array]:
        """b and beta in one call, returned as (b, beta): Drift b_i = L_F^(r_i) h_i of the full system (plant plus actuators), so y^(r) = b + beta u."""
    @overload
    def full_b_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[tuple[_Array, _Array], _Refused]: ...
    @overload
    def full_det_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """determinant of the full system's decoupling matrix."""
    @overload
    def full_det_beta(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def full_law(self, x: _ArrayLike, xa: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """feedback-linearising law u = beta^-1 (v - b)."""
    @overload
    def full_law(self, x: _ArrayLike, xa: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_alpha(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """alpha = -beta^-1 b."""
    @overload
    def full_alpha(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def full_singularity_margin(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """scale-free singularity margin of beta."""
    @overload
    def full_singularity_margin(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def c1(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """C1(x, x_a) = (db/dx) G + sum_k (dbeta/dx_k) x'_k with x' = f + G d(x_a), so that b_f = C1 u + C2 (eqs."""
    @overload
    def c1(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def c2(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """C2(x, x_a) = (db/dx) f + beta N f_a (eqs."""
    @overload
    def c2(self, x: _ArrayLike, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_t(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Normal-form coordinates of the actuator subsystem: each output and its Lie derivatives L_F^k h_i, k < r_i (relative degrees [2, 2])."""
    @overload
    def act_t(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_b(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Drift b_i = L_F^(r_i) h_i of the actuator subsystem, so y^(r) = b + beta u."""
    @overload
    def act_b(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Decoupling matrix beta_ij = L_(G_j) L_F^(r_i - 1) h_i of the actuator subsystem."""
    @overload
    def act_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_b_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> tuple[_Array, _Array]:
        """b and beta in one call, returned as (b, beta): Drift b_i = L_F^(r_i) h_i of the actuator subsystem, so y^(r) = b + beta u."""
    @overload
    def act_b_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[tuple[_Array, _Array], _Refused]: ...
    @overload
    def act_det_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """determinant of the actuator subsystem's decoupling matrix."""
    @overload
    def act_det_beta(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def act_law(self, xa: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """feedback-linearising law u = beta^-1 (v - b)."""
    @overload
    def act_law(self, xa: _ArrayLike, v: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_alpha(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """alpha = -beta^-1 b."""
    @overload
    def act_alpha(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def act_singularity_margin(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Scalar:
        """scale-free singularity margin of beta."""
    @overload
    def act_singularity_margin(self, xa: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Scalar, _Refused]: ...
    @overload
    def reference(self, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """Reference map y_a,d = reference(u): the actuator outputs that produce plant input u (inverse of the drive map)."""
    @overload
    def reference(self, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
    @overload
    def reference_jacobian(self, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["raise"] = "raise", threads: Optional[int] = None) -> _Array:
        """d reference / d u, for y_a,d' = (d reference / d u) u'."""
    @overload
    def reference_jacobian(self, u: _ArrayLike, params: _Params = None, *, on_singular: Literal["nan"], threads: Optional[int] = None) -> tuple[_Array, _Refused]: ...
