"""Random arguments for any table function of any model (values in [0.3, 1.2]: away from the bundled models' singular sets,
positive where a map takes roots or logarithms)."""

import numpy as np


def width(m, function, arg):
    """Entries per point of one argument of a function."""
    if arg in ("x", "xdot"):
        return m.n_states
    if arg == "xa":
        return m.n_actuator_states
    if arg == "u":
        return m.n_inputs
    if arg == "v":
        return len(m.actuator_output_names) if function.startswith("act_") else m.n_outputs
    raise AssertionError(f"unknown argument {arg}")


def arguments(m, function, rng, rows=None):
    """Positional arguments of m.<function>: one point each, or `rows` points as rows."""
    shape = () if rows is None else (rows,)
    return [rng.uniform(0.3, 1.2, shape + (width(m, function, a),)) for a in getattr(m, function).args]
