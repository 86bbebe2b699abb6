"""Every function `feedlin eval` prints, for every model, equals the package's call at the same point (bit for bit: the same
compiled function, and JSON keeps every digit), with default and overridden parameters."""

import numpy as np
import pytest

import feedlin

from conftest import array


def dyadic(a):
    """Multiples of 1/1024: short decimals that every float parser (serde_json's included) reads back exactly, so the CLI
    evaluates at the very point the package does."""
    return np.round(np.asarray(a) * 1024) / 1024


def point(m, rng):
    x = dyadic(rng.uniform(0.3, 1.2, m.n_states))
    xa = dyadic(rng.uniform(0.3, 1.2, m.n_actuator_states))
    v = dyadic(rng.uniform(-1, 1, m.n_outputs))
    return x, xa, v


def same(ours, theirs):
    np.testing.assert_array_equal(np.asarray(ours, dtype=float), array(theirs))


@pytest.mark.parametrize("name", feedlin.models())
@pytest.mark.parametrize("override", [False, True])
def test_every_eval_key_equals_the_package(cli_eval, name, override):
    m = feedlin.model(name)
    rng = np.random.default_rng(abs(hash(name)) % 2**32 + override)
    x, xa, v = point(m, rng)
    # A short decimal (6 digits) for the same reason.
    first = m.param_names[0]
    params = {first: float(f"{1.25 * m.param_defaults[first]:.6g}")} if override else {}
    pt = {"states": x.tolist(), "v": v.tolist()}
    if params:
        pt["parameters"] = params
    if m.has_actuators:
        pt["actuator_states"] = xa.tolist()
        pt["v_full"] = v.tolist()
    out = cli_eval(name, pt)
    plant = out["plant"]
    b, beta = m.b_beta(x, params=params)
    same(b, plant["b"])
    same(beta, plant["beta"])
    same(m.b(x, params=params), plant["b"])
    same(m.beta(x, params=params), plant["beta"])
    same(m.det_beta(x, params=params), plant["det_beta"])
    same(m.t(x, params=params), plant["t"])
    same(m.singularity_margin(x, params=params), plant["singularity_margin"])
    alpha, refused = m.alpha(x, params=params, on_singular="nan")
    assert refused == plant["singular"]
    if not refused:
        same(alpha, plant["alpha"])
    if "u" in plant["law"]:
        same(m.law(x, v, params=params), plant["law"]["u"])
    else:
        with pytest.raises(feedlin.SingularError) as e:
            m.law(x, v, params=params)
        assert e.value.margin == plant["law"]["margin"]
    if m.has_actuators:
        full = out["full"]
        bf, betaf = m.full_b_beta(x, xa, params=params)
        same(bf, full["b"])
        same(betaf, full["beta"])
        same(m.full_det_beta(x, xa, params=params), full["det_beta"])
        same(m.full_t(x, xa, params=params), full["t"])
        same(m.n(xa, params=params), full["n"])
        same(m.full_singularity_margin(x, xa, params=params), full["singularity_margin"])
        if "c1" in full:
            same(m.c1(x, xa, params=params), full["c1"])
            same(m.c2(x, xa, params=params), full["c2"])
        if "u" in full["law"]:
            same(m.full_law(x, xa, v, params=params), full["law"]["u"])
