"""Singular points: the ball and beam's law (det beta = 2 B r dtheta) refuses r = 0 and dtheta = 0 with feedlin.SingularError carrying
the margin `feedlin eval` reports; a batch names the first refused row, or with on_singular="nan" returns NaN rows and their mask."""

import numpy as np
import pytest

import feedlin

M = feedlin.model("ball_beam")
R, DTHETA = M.state_names.index("r"), M.state_names.index("dtheta")


def regular(rng, n=None):
    """States with r and dtheta in [0.3, 1.2] (off the singular set)."""
    return rng.uniform(0.3, 1.2, (M.n_states,) if n is None else (n, M.n_states))


@pytest.mark.parametrize("on_set", [R, DTHETA])
def test_law_on_the_singular_set_raises_with_the_cli_margin(cli_eval, on_set):
    x = regular(np.random.default_rng(on_set))
    x[on_set] = 0.0
    v = [0.5]
    with pytest.raises(feedlin.SingularError) as e:
        M.law(x, v)
    assert isinstance(e.value, feedlin.FeedlinError)
    assert e.value.index is None and e.value.function == "law"
    assert 0 <= e.value.margin < feedlin.SINGULARITY_TOLERANCE
    law = cli_eval("ball_beam", {"states": x.tolist(), "v": v})["plant"]["law"]
    assert law["error"] == "singular"
    assert e.value.margin == law["margin"]
    with pytest.raises(feedlin.SingularError):
        M.alpha(x)


def test_a_batch_raises_for_its_first_singular_row():
    rng = np.random.default_rng(11)
    # 3000 rows: two threads of 1500, a singular row in each; the first one is named.
    x = regular(rng, 3000)
    x[[2617, 1420], [R, DTHETA]] = 0.0
    with pytest.raises(feedlin.SingularError) as e:
        M.law(x, [0.5])
    assert e.value.index == 1420
    with pytest.raises(feedlin.SingularError) as single:
        M.law(x[1420], [0.5])
    assert e.value.margin == single.value.margin


def test_nan_mode_flags_exactly_the_singular_rows_and_keeps_the_others():
    rng = np.random.default_rng(12)
    x = regular(rng, 3000)
    bad = [3, 1420, 1617, 2999]
    x[bad, R] = 0.0
    u, refused = M.law(x, [0.5], on_singular="nan")
    assert np.flatnonzero(refused).tolist() == bad
    assert np.isnan(u[bad]).all()
    good = np.flatnonzero(~refused)
    assert np.isfinite(u[good]).all()
    np.testing.assert_array_equal(u[good], M.law(x[good], [0.5]))
    u0, r0 = M.law(x[3], [0.5], on_singular="nan")
    assert r0 is True and np.isnan(u0).all()


def test_off_the_singular_set_the_law_inverts_b_beta():
    x = regular(np.random.default_rng(13), 50)
    v = np.random.default_rng(14).uniform(-1, 1, (50, 1))
    u = M.law(x, v)
    b, beta = M.b_beta(x)
    np.testing.assert_allclose(b + (beta @ u[:, :, None])[:, :, 0], v, rtol=1e-12, atol=1e-12)


def test_det_beta_vanishes_on_the_singular_set_without_raising():
    x = regular(np.random.default_rng(15))
    x[R] = 0.0
    assert M.det_beta(x) == 0.0
    assert M.singularity_margin(x) < feedlin.SINGULARITY_TOLERANCE
