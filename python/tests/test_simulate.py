"""`Model.simulate` is the run `feedlin simulate` makes: the summary equals the CLI's one-line JSON summary, the trajectory equals its
CSV (to the CSV's 10 significant digits), options map to the flags, and refusals are exceptions."""

import csv
import json

import numpy as np
import pytest

import feedlin


def cli_run(cli, tmp_path, model, case, *flags):
    """The CLI's one-line summary (its last stdout line) and its CSV (header, rows)."""
    out = tmp_path / f"{model}-{case}"
    stdout = cli("simulate", model, "--case", case, "--out-dir", out, *flags)
    summary = json.loads(stdout.strip().splitlines()[-1])
    stem = f"case{case}_from_rest" if "--from-rest" in flags else f"case{case}"
    with open(out / f"{stem}.csv") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    return summary, header, data


def columns(header, data, names):
    """The CSV columns of these names (headers carry units: `phi [rad]`)."""
    index = [next(i for i, h in enumerate(header) if h.split(" [")[0] == n) for n in names]
    return data[:, index]


@pytest.mark.parametrize(
    "model,case,kwargs,flags",
    [
        ("trirotor", 3, {"reference": "circle", "integral": True, "t_end": 2.0},
         ["--reference", "circle", "--integral", "--t-end", "2"]),
        ("trirotor", 4, {"t_end": 1.5, "params": {"tau_m": 0.03}, "model_error": 5.0},
         ["--t-end", "1.5", "--param", "tau_m=0.03", "--model-error", "5"]),
        ("pvtol", 1, {"t_end": 3.0, "controller": "lqr", "initial": {"x": 0.1}},
         ["--t-end", "3", "--controller", "lqr", "--initial", "x=0.1"]),
        ("arm_servo", 3, {"t_end": 1.0, "sample_rate": 200.0, "c": 120.0},
         ["--t-end", "1", "--sample-rate", "200", "--c", "120"]),
        ("trirotor", 3, {"t_end": 1.5, "limits": True, "filter_wn": 30.0},
         ["--t-end", "1.5", "--limits", "--filter-wn", "30"]),
        ("trirotor", 3, {"t_end": 1.0, "limits": True, "limits_method": "saturate", "reference": "smooth"},
         ["--t-end", "1", "--limits", "--limits-method", "saturate", "--reference", "smooth"]),
    ],
)
def test_simulate_equals_the_cli_summary_and_csv(cli, tmp_path, model, case, kwargs, flags):
    m = feedlin.model(model)
    run = m.simulate(case, **kwargs)
    summary, header, data = cli_run(cli, tmp_path, model, case, *flags)
    assert run["summary"] == summary
    assert run["t"].shape == (len(data),)
    np.testing.assert_allclose(run["t"], data[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(run["x"], columns(header, data, m.state_names), rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(run["y"], columns(header, data, m.output_names), rtol=1e-9, atol=1e-300)
    np.testing.assert_allclose(run["u"], columns(header, data, m.input_names), rtol=1e-9, atol=1e-300)
    if case > 1:
        assert run["xa"].shape == (len(data), m.n_actuator_states)
        np.testing.assert_allclose(run["xa"], columns(header, data, m.actuator_state_names), rtol=1e-9, atol=1e-300)
    else:
        assert run["xa"].shape == (len(data), 0)


def test_the_summary_has_the_contract_keys_and_the_trajectory_the_model_dimensions():
    m = feedlin.model("trirotor")
    run = m.simulate(1, t_end=1.0)
    for key in ["case", "diverged", "t_diverged", "settling_time_s", "final_error", "internal_stable", "state_max_abs",
                "reference_reachable", "crossover"]:
        assert key in run["summary"]
    assert run["summary"]["case"] == 1
    n = len(run["t"])
    assert run["x"].shape == (n, m.n_states) and run["y"].shape == (n, m.n_outputs)
    np.testing.assert_array_equal(run["x"][0], run["x0"])


def test_unsupported_cases_and_bad_options_are_refused():
    with pytest.raises(ValueError, match="actuator"):
        feedlin.model("pvtol").simulate(3)
    m = feedlin.model("trirotor")
    with pytest.raises(ValueError):
        m.simulate(5)
    with pytest.raises(ValueError):
        m.simulate(1, dt=-1.0)
    with pytest.raises(ValueError):
        m.simulate(1, reference="spiral")
    with pytest.raises(KeyError):
        m.simulate(1, params={"no_such_parameter": 1.0})
    with pytest.raises(ValueError):
        m.simulate(1, t_end=1e4, dt=1e-4)
    with pytest.raises(ValueError, match="limits"):
        m.simulate(3, filter_wn=30.0)
    with pytest.raises(ValueError, match="continuous time"):
        m.simulate(3, limits=True, sample_rate=100.0)


def test_from_rest_classical_run_ends_singular_as_the_cli_does(cli, tmp_path):
    run = feedlin.model("trirotor").simulate(4, from_rest=True, t_end=1.0)
    summary, _, _ = cli_run(cli, tmp_path, "trirotor", 4, "--from-rest", "--t-end", "1")
    assert run["summary"] == summary
    assert run["summary"]["singular"] is True


def test_simulate_takes_every_run_flag_of_the_cli(cli):
    """A flag added to `feedlin simulate` must reach Model.simulate too (files, formats and --all are the CLI's own business)."""
    import inspect
    import re

    flags = set(re.findall(r"^\s+(?:-\w, )?--([a-z0-9-]+)", cli("simulate", "--help"), re.M))
    # --replay reads a campaign's run file (montecarlo's business, like files and formats); --spec selects the model (feedlin.load).
    cli_only = {"case", "all", "out-dir", "format", "json", "help", "replay", "spec"}
    renamed = {"param": "params"}
    kwargs = set(inspect.signature(feedlin.Model.simulate).parameters) - {"self"}
    wanted = {renamed.get(f, f.replace("-", "_")) for f in flags - cli_only}
    assert {"reference", "integral", "t_end", "limits"} <= wanted, "the help text was read"
    assert wanted <= kwargs, f"flags without a keyword: {sorted(wanted - kwargs)}"
    assert "case" in kwargs


def test_a_run_stopped_before_its_first_sample_has_no_final_error_as_in_the_cli(cli, tmp_path):
    """r = 5000 is within the state limit but 5000 from the reference: the run stops at t = 0 with no sample to measure, so
    final_error is None (the start's error is no measurement of the run), as the CLI prints null."""
    run = feedlin.model("ball_beam").simulate(1, initial={"r": 5000.0})
    summary, _, _ = cli_run(cli, tmp_path, "ball_beam", 1, "--initial", "r=5000")
    assert run["summary"]["diverged"] is True and run["summary"]["t_diverged"] == 0.0
    assert run["summary"]["final_error"] is None
    assert run["summary"] == summary
    assert run["t"].shape == (0,)


def test_reference_reachable_is_true_or_none_never_false(cli, tmp_path):
    """True where an equilibrium was found, None where the search found none (not found is not proven absent)."""
    for name in feedlin.models():
        m = feedlin.model(name)
        got = m.simulate(m.cases[0], t_end=0.05)["summary"]["reference_reachable"]
        assert got is True or got is None, f"{name}: reference_reachable = {got!r}"
    # The cart cannot hold the pole at 0.2 rad still: no equilibrium there.
    run = feedlin.model("cart_pole").simulate(1, target={"angle": 0.2}, t_end=0.5)
    summary, _, _ = cli_run(cli, tmp_path, "cart_pole", 1, "--target", "angle=0.2", "--t-end", "0.5")
    assert run["summary"]["reference_reachable"] is None
    assert any("no equilibrium" in w for w in run["warnings"]), run["warnings"]
    assert run["summary"] == summary
    assert feedlin.model("pvtol").simulate(1, t_end=0.05)["summary"]["reference_reachable"] is True


def test_the_crossover_is_wc_else_the_default_the_cli_uses(cli, tmp_path):
    m = feedlin.model("pvtol")
    assert m.simulate(1, t_end=0.05, wc=[2.0, 3.5])["summary"]["crossover"] == [2.0, 3.5]
    for name, case in [("pmsm", 1), ("trirotor", 3)]:
        run = feedlin.model(name).simulate(case, t_end=0.05)
        summary, _, _ = cli_run(cli, tmp_path, name, case, "--t-end", "0.05")
        w = run["summary"]["crossover"]
        assert len(w) == feedlin.model(name).n_outputs and all(v > 0 for v in w), w
        assert w == summary["crossover"]


def test_integrating_states_appear_only_where_a_state_integrates_an_output(cli, tmp_path):
    """The PMSM's rotor angle integrates its speed output (its zero dynamics are theta' = w): the summary names it with what it
    integrates (the speed output), as the CLI's does; a model without such a state has no integrating_states key at all."""
    m = feedlin.model("pmsm")
    run = m.simulate(1, t_end=0.05)
    summary, _, _ = cli_run(cli, tmp_path, "pmsm", 1, "--t-end", "0.05")
    got = run["summary"]["integrating_states"]
    assert list(got) == ["theta"] and "y_speed" in got["theta"], got
    assert run["summary"] == summary
    assert "integrating_states" not in feedlin.model("pvtol").simulate(1, t_end=0.05)["summary"]
