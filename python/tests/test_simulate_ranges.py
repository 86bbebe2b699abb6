"""Model.simulate refuses what `feedlin simulate` refuses, and only that: on both sides of every numeric flag's bound the binary's
usage error (exit 2 naming the flag) goes with a ValueError naming the keyword, and a value the binary takes Python takes too.
python/src/simulate.rs restates the CLI's ranges (src/cli/values.rs is private to feedlin::cli), so this is what keeps them equal.
Also the summary keys the CLI gained: crossover, integrating_states, reference_reachable (True or None, never False)."""

import json
import re
import subprocess

import pytest

import feedlin

SHORT = {"t_end": 0.05}
# Case 3 of the tri-rotor for the inner loop's keywords, with limits for the command filter's.
TRI3 = ("trirotor", 3, {}, [])
TRI3_LIMITS = ("trirotor", 3, {"limits": True}, ["--limits"])
PVTOL1 = ("pvtol", 1, {}, [])
# Case 3 on the extended Kalman filter (issue 35): its rate and initial estimate have ranges of their own.
TRI3_EKF = ("trirotor", 3, {"estimator": "ekf"}, ["--estimator", "ekf"])

# (keyword, CLI flag, value, accepted by the CLI, where). Values at and just beyond each documented bound.
BOUNDS = [
    ("wc", "wc", 1e6, True, PVTOL1),
    ("wc", "wc", 1.000001e6, False, PVTOL1),
    ("wc", "wc", 0.0, False, PVTOL1),
    ("c", "c", 1e6, True, TRI3),
    ("c", "c", 1.000001e6, False, TRI3),
    ("c", "c", -1.0, False, TRI3),
    ("filter_tau", "filter-tau", 1e-6, True, TRI3),
    ("filter_tau", "filter-tau", 9.99e-7, False, TRI3),
    ("filter_tau", "filter-tau", 1e3, True, TRI3),
    ("filter_tau", "filter-tau", 1000.001, False, TRI3),
    ("filter_wn", "filter-wn", 1e6, True, TRI3_LIMITS),
    ("filter_wn", "filter-wn", 1.000001e6, False, TRI3_LIMITS),
    ("filter_zeta", "filter-zeta", 1e3, True, TRI3_LIMITS),
    ("filter_zeta", "filter-zeta", 1000.001, False, TRI3_LIMITS),
    ("filter_zeta", "filter-zeta", 0.0, False, TRI3_LIMITS),
    ("dt", "dt", 0.01, True, PVTOL1),
    ("dt", "dt", 0.0101, False, PVTOL1),
    ("dt", "dt", 0.0, False, PVTOL1),
    ("t_end", "t-end", 1000.01, False, PVTOL1),
    ("t_end", "t-end", -1.0, False, PVTOL1),
    ("model_error", "model-error", 1000.0, True, PVTOL1),
    ("model_error", "model-error", 1000.001, False, PVTOL1),
    ("model_error", "model-error", -99.9, True, PVTOL1),
    ("model_error", "model-error", -100.0, False, PVTOL1),
    ("initial", "initial", ("x", 1e4), True, PVTOL1),
    ("initial", "initial", ("x", -10000.01), False, PVTOL1),
    ("target", "target", ("out_z", -1e4), True, PVTOL1),
    ("target", "target", ("out_z", 10000.01), False, PVTOL1),
    ("params", "param", ("g", 1e12), True, PVTOL1),
    ("params", "param", ("g", -1.000001e12), False, PVTOL1),
    # With t_end = 0.05 s: a period of at most 0.05 s (20 Hz), and t_end * rate at most 1e7 updates (2e8 Hz).
    ("sample_rate", "sample-rate", 20.0, True, PVTOL1),
    ("sample_rate", "sample-rate", 19.9, False, PVTOL1),
    ("sample_rate", "sample-rate", 2.1e8, False, PVTOL1),
    ("measurement_rate", "measurement-rate", 1000.0, True, TRI3_EKF),
    ("measurement_rate", "measurement-rate", 1.00001e5, False, TRI3_EKF),
    ("measurement_rate", "measurement-rate", 0.0, False, TRI3_EKF),
    ("initial_estimate", "initial-estimate", ("vx", 1e4), True, TRI3_EKF),
    ("initial_estimate", "initial-estimate", ("vx", -10000.01), False, TRI3_EKF),
]


def python_value(m, keyword, value):
    if keyword == "wc":
        return [value] * m.n_outputs
    if isinstance(value, tuple):
        return {value[0]: value[1]}
    return value


def cli_value(m, keyword, value):
    if keyword == "wc":
        return ",".join([repr(value)] * m.n_outputs)
    if isinstance(value, tuple):
        return f"{value[0]}={value[1]!r}"
    return repr(value)


def case_id(bound):
    keyword, _, value, accepted, (model, case, _, _) = bound
    value = f"{value[0]}={value[1]!r}" if isinstance(value, tuple) else repr(value)
    return f"{keyword}:{value}:{'taken' if accepted else 'refused'}:{model}-{case}"


@pytest.mark.parametrize("keyword,flag,value,accepted,where", [pytest.param(*b, id=case_id(b)) for b in BOUNDS])
def test_python_refuses_exactly_what_the_cli_refuses(feedlin_bin, tmp_path, keyword, flag, value, accepted, where):
    model, case, kwargs, flags = where
    m = feedlin.model(model)
    kwargs = {**SHORT, **kwargs, keyword: python_value(m, keyword, value)}
    # `--flag=VALUE`, so clap does not take a negative value for a flag of its own.
    args = [str(feedlin_bin), "simulate", model, "--case", str(case), "--out-dir", str(tmp_path / "out"), "--t-end", "0.05"]
    if keyword == "t_end":
        args = args[:-2]
    args += [*flags, f"--{flag}={cli_value(m, keyword, value)}"]
    p = subprocess.run(args, capture_output=True, text=True)
    if not accepted:
        assert p.returncode == 2, f"the CLI took {' '.join(args[1:])} (exit {p.returncode}): this test's bound is stale"
        assert f"--{flag}" in p.stderr, p.stderr
        with pytest.raises(ValueError, match=rf"\b{keyword}\b"):
            m.simulate(case, **kwargs)
        return
    assert p.returncode == 0, f"the CLI refused {' '.join(args[1:])} (exit {p.returncode}): {p.stderr}"
    run = m.simulate(case, **kwargs)
    assert run["summary"] == json.loads(p.stdout.strip().splitlines()[-1])


def test_every_range_the_cli_help_states_is_tested_here(cli):
    """A numeric flag whose help states a range (`in (0, 1e6]`, `|VALUE| <= 1e4`, `at most ...`) has its bound in BOUNDS, so a
    range added to the CLI later is not silently missing from Model.simulate."""
    text = cli("simulate", "--help")
    ranged = set()
    for block in re.split(r"\n(?=\s+(?:-\w, )?--)", text):
        name = re.match(r"\s+(?:-\w, )?--([a-z0-9-]+)", block)
        if name and re.search(r"\bin [(\[]|\|VALUE\| <=|at most|at least", block):
            ranged.add(name.group(1))
    assert {"wc", "c", "dt"} <= ranged, f"the help text was read: {sorted(ranged)}"
    covered = {flag for _, flag, _, _, _ in BOUNDS}
    assert ranged <= covered, f"ranges without a test here: {sorted(ranged - covered)}"
