"""The package's model API against the command line: the same models, names, dimensions and parameter defaults; parameters by name;
one method per table entry plus the b/beta pairs."""

import json

import numpy as np
import pytest

import feedlin


def test_models_lists_what_the_cli_lists(cli):
    assert feedlin.models() == cli("models").split()


def test_attributes_equal_the_cli_model_descriptions(cli):
    for d in json.loads(cli("models", "--json"))["models"]:
        m = feedlin.model(d["name"])
        assert m.name == d["name"]
        assert m.doc == d["doc"]
        assert m.state_names == d["states"]
        assert m.input_names == d["inputs"]
        assert m.output_names == d["outputs"]
        assert m.param_defaults == d["parameters"]
        assert sorted(m.param_names) == sorted(d["parameters"])  # the CLI prints them as a JSON object, keys sorted
        assert m.relative_degrees == d["relative_degrees"]
        assert m.has_actuators == d["has_actuators"]
        assert m.actuator_state_names == d["actuator_states"]
        assert m.actuator_input_names == d["actuator_inputs"]
        assert m.singular_set == d["singular_set"]
        assert m.det_beta_factored == d["det_beta"]
        assert (m.n_states, m.n_inputs, m.n_outputs, m.n_params) == (
            len(d["states"]), len(d["inputs"]), len(d["outputs"]), len(d["parameters"]))
        assert len(m.state_descriptions) == m.n_states
        assert len(m.input_descriptions) == m.n_inputs
        assert len(m.actuator_state_descriptions) == m.n_actuator_states


def same_json(a, b, path=""):
    """Equal JSON values; numbers to 2 ulp, since the CLI re-parses the embedded report with serde_json, whose float parsing can be
    one ulp off (Python's json parses the embedded text exactly)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            same_json(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            same_json(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert abs(a - b) <= 2 * np.spacing(max(abs(a), abs(b))), (path, a, b)
    else:
        assert a == b, (path, a, b)


def test_report_data_is_the_cli_report(cli):
    for name in feedlin.models():
        same_json(feedlin.model(name).report_data, json.loads(cli("report", name, "--json")), name)


def test_unknown_model_is_a_key_error_naming_the_models():
    with pytest.raises(KeyError, match="trirotor"):
        feedlin.model("no_such_model")


def test_params_overrides_by_name_and_keeps_the_other_defaults():
    m = feedlin.model("trirotor")
    name = m.param_names[0]
    p = m.params(**{name: 2.5 * m.param_defaults[name]})
    assert p[0] == 2.5 * m.param_defaults[name]
    np.testing.assert_array_equal(p[1:], [m.param_defaults[n] for n in m.param_names[1:]])
    with pytest.raises(KeyError, match=m.param_names[-1]):
        m.params(not_a_parameter=1.0)


def test_every_table_function_and_pair_is_a_method_and_in_dir():
    for name in feedlin.models():
        m = feedlin.model(name)
        assert {"b", "beta", "law", "b_beta", "det_beta", "t", "f", "g", "h"} <= set(m.functions)
        assert ("full_b_beta" in m.functions) == m.has_actuators
        for f in m.functions:
            fn = getattr(m, f)
            assert isinstance(fn, feedlin.Function) and fn.name == f and fn.doc
            assert f in dir(m)
        with pytest.raises(AttributeError):
            m.no_such_function


def test_params_as_dict_array_or_positional_give_the_same_values():
    m = feedlin.model("trirotor")
    x = np.linspace(-0.5, 0.5, m.n_states)
    name = m.param_names[1]
    scaled = {name: 1.3 * m.param_defaults[name]}
    by_dict = m.b(x, params=scaled)
    np.testing.assert_array_equal(by_dict, m.b(x, params=m.params(**scaled)))
    np.testing.assert_array_equal(by_dict, m.b(x, m.params(**scaled)))
    np.testing.assert_array_equal(m.b(x), m.b(x, params=None))


def test_wrong_lengths_and_shapes_are_value_errors():
    m = feedlin.model("trirotor")
    with pytest.raises(ValueError):
        m.b(np.zeros(m.n_states - 1))
    with pytest.raises(ValueError):
        m.b(np.zeros((2, 3, m.n_states)))
    with pytest.raises(ValueError):
        m.law(np.zeros((4, m.n_states)), np.zeros((5, m.n_outputs)))
    with pytest.raises(TypeError):
        m.law(np.zeros(m.n_states))
