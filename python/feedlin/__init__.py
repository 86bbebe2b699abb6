"""feedlin from Python: the compiled-in, verified feedback-linearising laws of feedlin's models on numpy arrays.

    import numpy as np, feedlin
    feedlin.models()                       # ['arm_servo', 'ball_beam', ..., 'trirotor', ...]
    m = feedlin.model("trirotor")
    x = np.zeros(m.n_states); x[8] = 0.3   # states in m.state_names order
    b, beta = m.b_beta(x)                  # y^(r) = b + beta u
    u = m.law(x, v=np.zeros(m.n_outputs))  # u = beta^-1 (v - b); feedlin.SingularError where beta is singular
    B, BETA = m.b_beta(np.tile(x, (10000, 1)))   # 10000 points in one call, on all cores
    run = m.simulate(3, reference="circle", integral=True)   # the same run as `feedlin simulate trirotor --case 3 ...`
    p = feedlin.load("pendulum.toml")      # a spec of your own, generated now, compiled at load time (no rustc): the same API

Every function of a model's table is a method (``m.functions`` lists them); a 2-D argument of N rows evaluates N points and gives
outputs with a leading axis of N, row i equal to the single call on row i. See the README's "From Python".
"""

from ._feedlin import (  # noqa: F401  (re-exported)
    SINGULARITY_TOLERANCE,
    FeedlinError,
    Function,
    Model,
    NonFiniteError,
    SingularError,
    __version__,
    model,
    models,
)

try:  # the generator is a default feature of the package; a build without it has no load/loads
    from ._feedlin import SpecError, load, loads  # noqa: F401
except ImportError:  # pragma: no cover
    pass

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
