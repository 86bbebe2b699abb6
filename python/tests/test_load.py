"""feedlin.load(path) and feedlin.loads(text, name=...): a spec generated in this process and interpreted (no compiling) is a
Model with the API of feedlin.model(name): the same numbers as the compiled model (1e-12), batches, SingularError, simulate, report;
a spec never compiled anywhere gives the numbers of an independent derivation; a refused spec is SpecError with its location."""

import math

import numpy as np
import pytest

import feedlin
from conftest import ROOT

PENDULUM = """
doc = "Pendulum driven by a torque, never compiled into feedlin"

[parameters]
m = 0.7
l = 0.4
g = 9.81
c = 0.1

[states]
theta = "angle [rad]"
omega = "rate [rad/s]"

[inputs]
tau = "torque [N m]"

[dynamics]
theta = "omega"
omega = "-g/l*sin(theta) - c*omega/(m*l^2) + tau/(m*l^2)"

[outputs]
y = "theta"
"""


def test_a_loaded_bundled_spec_computes_what_the_compiled_model_computes():
    loaded = feedlin.load(ROOT / "models" / "trirotor.toml")
    compiled = feedlin.model("trirotor")
    assert loaded.functions == compiled.functions
    rng = np.random.default_rng(3)
    X = rng.uniform(-1.0, 1.0, (500, loaded.n_states))
    for (b1, beta1), (b2, beta2) in [(loaded.b_beta(X), compiled.b_beta(X))]:
        np.testing.assert_allclose(b1, b2, rtol=1e-12, atol=1e-12 * np.abs(b2).max())
        np.testing.assert_allclose(beta1, beta2, rtol=1e-12, atol=1e-12 * np.abs(beta2).max())
    V = rng.uniform(-1.0, 1.0, (500, loaded.n_outputs))
    np.testing.assert_allclose(loaded.law(X, V), compiled.law(X, V), rtol=1e-10, atol=1e-12)
    assert loaded.report == compiled.report


def test_loads_of_a_spec_never_compiled_matches_an_independent_derivation():
    m = feedlin.loads(PENDULUM, name="pendulum_held_out")
    assert m.name == "pendulum_held_out" and m.state_names == ["theta", "omega"]
    mass, l, g, c = 0.7, 0.4, 9.81, 0.1
    for theta, omega in [(0.3, -0.5), (-1.1, 2.0), (2.5, 0.1)]:
        b, beta = m.b_beta(np.array([theta, omega]))
        # y = theta, relative degree 2: y'' = -g/l sin(theta) - c omega/(m l^2) + tau/(m l^2).
        assert math.isclose(b[0], -g / l * math.sin(theta) - c * omega / (mass * l * l), rel_tol=1e-13)
        assert math.isclose(beta[0, 0], 1.0 / (mass * l * l), rel_tol=1e-13)
        u = m.law(np.array([theta, omega]), v=np.array([0.2]))
        assert math.isclose(u[0], (0.2 - b[0]) / beta[0, 0], rel_tol=1e-12)
    X = np.array([[0.3, -0.5], [-1.1, 2.0]])
    B, BETA = m.b_beta(X)
    assert B.shape == (2, 1) and BETA.shape == (2, 1, 1)
    assert B[1, 0] == m.b_beta(X[1])[0][0]
    run = m.simulate(1)
    assert run["summary"]["diverged"] is False


def test_a_loaded_model_refuses_a_singular_point_with_singular_error():
    m = feedlin.loads(PENDULUM.replace('y = "theta"', 'y = "sin(theta)"'), name="pendulum_sin")
    # y = sin(theta): beta = cos(theta) / (m l^2) vanishes at theta = pi/2.
    with pytest.raises(feedlin.SingularError):
        m.law(np.array([math.pi / 2, 0.0]), v=np.array([0.0]))


def test_a_refused_spec_is_spec_error_with_its_location(tmp_path):
    with pytest.raises(feedlin.SpecError, match=r"bad\.toml:\d+:\d+"):
        feedlin.loads(PENDULUM.replace("tau/(m*l^2)", "tau/(m*l^2) + q"), name="bad")
    with pytest.raises(OSError):
        feedlin.load(tmp_path / "missing.toml")


def test_a_loaded_trirotor_simulates_case_3_as_the_compiled_one():
    loaded = feedlin.load(ROOT / "models" / "trirotor.toml")
    a, b = loaded.simulate(3)["summary"], feedlin.model("trirotor").simulate(3)["summary"]
    for k, v in b.items():
        if isinstance(v, float):
            assert math.isclose(a[k], v, rel_tol=1e-9, abs_tol=1e-12), k
