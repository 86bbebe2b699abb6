"""Arguments of the function methods: any memory layout gives the values of the C-ordered array (Fortran order, negative and
non-unit strides, unaligned buffers; 0-d, 1-d and 2-d), row i of a batch equal to the single call on C-ordered row i; and bad
arguments are the caller's errors, named: NaN or infinity in an argument, None, object, bool, complex or string arrays, wrong
widths even in an empty batch, unknown or non-numeric parameter names and values."""

import numpy as np
import pytest

import feedlin

from helpers import width

ROWS = 7


def layouts(a):
    """(label, array) pairs holding the values of `a` in other memory layouts; `a` is 1-D or 2-D."""
    a = np.ascontiguousarray(a)
    out = [("fortran order", np.asfortranarray(a))]
    out.append(("reversed first axis", a[::-1].copy()[::-1]))
    wide = np.zeros(a.shape[:-1] + (2 * a.shape[-1],))
    wide[..., ::2] = a
    out.append(("every other entry of a wider array", wide[..., ::2]))
    if a.ndim == 2:
        out.append(("reversed columns", a[:, ::-1].copy()[:, ::-1]))
        out.append(("transposed copy, transposed back", a.T.copy().T))
        tall = np.zeros((2 * a.shape[0], a.shape[1]))
        tall[::2] = a
        out.append(("every other row of a taller array", tall[::2]))
        both = np.zeros((2 * a.shape[0], 2 * a.shape[1]))
        both[::2, ::2] = a
        out.append(("strided in both axes, reversed", both[::2, ::2][::-1].copy()[::-1]))
    buf = np.zeros(a.size * 8 + 1, dtype=np.uint8)
    unaligned = np.frombuffer(buf.data, dtype=np.float64, count=a.size, offset=1).reshape(a.shape)
    unaligned[...] = a
    assert not unaligned.flags.aligned
    out.append(("unaligned", unaligned))
    for label, view in out:
        np.testing.assert_array_equal(view, a, err_msg=label)
    return out


def rowwise(fn, args, batched, **kw):
    """The single calls on C-ordered copies of each row of the batched arguments (the others as given), stacked."""
    results = []
    for i in range(ROWS):
        one = [np.ascontiguousarray(a[i]) if b else a for a, b in zip(args, batched)]
        results.append(fn(*one, **{k: (np.ascontiguousarray(v[i]) if k == "params" and np.ndim(v) == 2 else v)
                                   for k, v in kw.items()}))
    if isinstance(results[0], tuple):
        return tuple(np.stack(r) for r in zip(*results))
    return np.stack(results)


def same(got, want, label):
    if isinstance(want, tuple):
        assert isinstance(got, tuple) and len(got) == len(want), label
        for g, w in zip(got, want):
            np.testing.assert_array_equal(g, w, err_msg=label)
    else:
        np.testing.assert_array_equal(got, want, err_msg=label)


TRI = feedlin.model("trirotor")


def tri_point(rng, rows=ROWS):
    x = rng.uniform(-0.4, 0.4, (rows, TRI.n_states))
    xa = rng.uniform(0.6, 1.2, (rows, TRI.n_actuator_states))
    v = rng.uniform(-1, 1, (rows, TRI.n_outputs))
    return x, xa, v


def test_states_in_any_layout_give_the_row_by_row_values():
    x, xa, v = tri_point(np.random.default_rng(1))
    want_law = rowwise(TRI.law, [x, v[0]], [True, False])
    want_bb = rowwise(TRI.b_beta, [x], [True])
    for label, xl in layouts(x):
        same(TRI.law(xl, v[0]), want_law, f"law, x {label}")
        same(TRI.b_beta(xl), want_bb, f"b_beta, x {label}")
    # One point (1-D) in other layouts: the single call on the C-ordered point.
    for label, xl in layouts(x[2]):
        same(TRI.b_beta(xl), TRI.b_beta(x[2].copy()), f"b_beta, one point {label}")


def test_virtual_inputs_in_any_layout_give_the_row_by_row_values():
    x, xa, v = tri_point(np.random.default_rng(2))
    want = rowwise(TRI.law, [x, v], [True, True])
    for label, vl in layouts(v):
        same(TRI.law(x, vl), want, f"law, v {label}")
        same(TRI.law(x, v=vl), want, f"law, v= {label}")
    for label, vl in layouts(v[3]):
        same(TRI.law(x[3], vl), TRI.law(x[3].copy(), v[3].copy()), f"law, one v {label}")
    # A one-entry v as 0-d array, numpy scalar, Python float and 1-D view of a wider array.
    bb = feedlin.model("ball_beam")
    xb = np.array([0.5, 0.1, 0.2, 1.0])
    want = bb.law(xb, np.array([0.25]))
    for label, vb in [("0-d array", np.array(0.25)), ("numpy scalar", np.float64(0.25)), ("float", 0.25),
                      ("strided 1-D", np.array([0.25, 9.0])[::2]), ("reversed 1-D", np.array([9.0, 0.25])[:0:-1])]:
        same(bb.law(xb, vb), want, f"ball_beam law, v {label}")


def test_parameters_per_row_in_any_layout_give_the_row_by_row_values():
    x, xa, v = tri_point(np.random.default_rng(3))
    p = np.array(TRI.params()) * np.random.default_rng(4).uniform(0.8, 1.2, (ROWS, TRI.n_params))
    want_bb = rowwise(TRI.b_beta, [x], [True], params=p)
    want_full = rowwise(TRI.full_law, [x, xa, v], [True, True, True], params=p)
    for label, pl in layouts(p):
        same(TRI.b_beta(x, params=pl), want_bb, f"b_beta, params {label}")
        same(TRI.b_beta(x, pl), want_bb, f"b_beta, positional params {label}")
        same(TRI.full_law(x, xa, v, params=pl), want_full, f"full_law, params {label}")
    for label, pl in layouts(p[1]):
        same(TRI.b(x[1], params=pl), TRI.b(x[1].copy(), params=p[1].copy()), f"b, one params {label}")


def test_actuator_states_in_any_layout_give_the_row_by_row_values():
    x, xa, v = tri_point(np.random.default_rng(5))
    want_bb = rowwise(TRI.full_b_beta, [x, xa], [True, True])
    want_law = rowwise(TRI.full_law, [x, xa, v], [True, True, True])
    want_n = rowwise(TRI.n, [xa], [True])
    for label, xal in layouts(xa):
        same(TRI.full_b_beta(x, xal), want_bb, f"full_b_beta, xa {label}")
        same(TRI.full_law(x, xal, v), want_law, f"full_law, xa {label}")
        same(TRI.n(xal), want_n, f"n, xa {label}")
        # Every argument in the same odd layout at once.
        xl = dict(layouts(x))[label]
        vl = dict(layouts(v))[label]
        same(TRI.full_law(xl, xal, vl), want_law, f"full_law, all arguments {label}")


@pytest.mark.parametrize("name", feedlin.models())
def test_fortran_ordered_batches_equal_row_by_row_calls_for_every_function(name):
    m = feedlin.model(name)
    rng = np.random.default_rng(len(name) + 100)
    for f in m.functions:
        fn = getattr(m, f)
        args = [rng.uniform(0.3, 1.2, (ROWS, width(m, f, a))) for a in fn.args]
        want, want_refused = fn(*args, on_singular="nan")
        got, refused = fn(*[np.asfortranarray(a) for a in args], on_singular="nan")
        np.testing.assert_array_equal(refused, want_refused)
        same(got, want, f"{name}.{f}")
        for i in range(ROWS):
            single, r = fn(*[a[i].copy() for a in args], on_singular="nan")
            assert r == refused[i]
            same(tuple(g[i] for g in got) if isinstance(got, tuple) else got[i], single, f"{name}.{f} row {i}")


def test_a_nan_or_infinite_argument_is_a_value_error_naming_it():
    x = np.zeros(TRI.n_states)
    xa = np.ones(TRI.n_actuator_states)
    cases = [
        ("v", lambda: TRI.law(x, [np.nan] * TRI.n_outputs)),
        ("v", lambda: TRI.law(x, v=[0.0] * (TRI.n_outputs - 1) + [np.inf])),
        ("x", lambda: TRI.b_beta(np.full(TRI.n_states, -np.inf))),
        ("x", lambda: TRI.f(np.where(np.arange(TRI.n_states) == 4, np.nan, 0.0))),
        ("xa", lambda: TRI.full_b_beta(x, np.full(TRI.n_actuator_states, np.nan))),
        ("params", lambda: TRI.b(x, params=np.full(TRI.n_params, np.nan))),
        ("M", lambda: TRI.b(x, params={"M": np.nan})),
        ("M", lambda: TRI.params(M=np.inf)),
    ]
    for arg, call in cases:
        with pytest.raises(ValueError, match=f"`{arg}`") as e:
            call()
        assert not isinstance(e.value, feedlin.FeedlinError), arg
        assert "not finite" in str(e.value), str(e.value)
    # The ball and beam's law used to blame b and beta for a NaN v; on_singular="nan" does not turn the caller's NaN into a flag.
    bb = feedlin.model("ball_beam")
    for mode in ("raise", "nan"):
        with pytest.raises(ValueError, match="`v`"):
            bb.law([0.5, 0.1, 0.2, 1.0], [np.nan], on_singular=mode)
    # In a batch the message names the row and entry.
    X = np.zeros((5, TRI.n_states))
    X[3, 7] = np.nan
    with pytest.raises(ValueError, match=r"`x`.*row 3, entry 7"):
        TRI.b(X)


def test_real_dtypes_are_converted_and_none_or_non_numeric_arrays_are_type_errors_naming_the_argument():
    rng = np.random.default_rng(6)
    xi = rng.integers(-2, 3, (ROWS, TRI.n_states))
    want = TRI.b_beta(xi.astype(np.float64))
    for dtype in (np.int64, np.int32, np.int8, np.float32, np.dtype(">f8"), np.dtype(">i4")):
        same(TRI.b_beta(xi.astype(dtype)), want, f"dtype {dtype}")
    same(TRI.b_beta(xi.astype(np.uint8)[:, ::-1]), TRI.b_beta(xi.astype(np.uint8)[:, ::-1].astype(float)), "uint8 reversed")
    same(TRI.b_beta(xi.tolist()), want, "nested lists of ints")
    p = TRI.params()
    same(TRI.b(xi[0], params=p.astype(np.float32)), TRI.b(xi[0].astype(float), params=p.astype(np.float32).astype(float)),
         "float32 params")
    x = np.zeros(TRI.n_states)
    v = np.zeros(TRI.n_outputs)
    bb = feedlin.model("ball_beam")
    cases = [
        ("v", lambda: bb.law([0.5, 0.1, 0.2, 1.0], None)),
        ("v", lambda: TRI.law(x, None)),
        ("x", lambda: TRI.b_beta(None)),
        ("x", lambda: TRI.b(np.array([0.0] * TRI.n_states, dtype=object))),
        ("x", lambda: TRI.b([0.0] * (TRI.n_states - 1) + [None])),
        ("x", lambda: TRI.b(np.zeros(TRI.n_states, dtype=bool))),
        ("v", lambda: TRI.law(x, v.astype(complex))),
        ("v", lambda: TRI.law(x, ["0"] * TRI.n_outputs)),
        ("x", lambda: TRI.b(np.ma.masked_array(x, mask=np.arange(TRI.n_states) == 0))),
        ("params", lambda: TRI.b(x, params=np.array(TRI.params(), dtype=object))),
        ("params", lambda: TRI.b(x, params="M")),
        ("M", lambda: TRI.b(x, params={"M": "1.0"})),
        ("M", lambda: TRI.b(x, params={"M": True})),
        ("M", lambda: TRI.params(M=None)),
    ]
    for arg, call in cases:
        with pytest.raises(TypeError, match=f"`{arg}`"):
            call()


@pytest.mark.parametrize("name", feedlin.models())
def test_wrong_widths_are_refused_even_in_an_empty_batch(name):
    m = feedlin.model(name)
    for f in m.functions:
        fn = getattr(m, f)
        widths = [width(m, f, a) for a in fn.args]
        # The right widths: an empty batch is an empty result of the right shape.
        got = fn(*[np.zeros((0, w)) for w in widths])
        shapes = fn.shape if isinstance(got, tuple) else (fn.shape,)
        for g, s in zip(got if isinstance(got, tuple) else (got,), shapes):
            assert g.shape == (0, *s), f
        for k, arg in enumerate(fn.args):
            for wrong in (widths[k] + 1, max(widths[k] - 1, 0) if widths[k] != 1 else 2):
                bad = [np.zeros((0, wrong if j == k else w)) for j, w in enumerate(widths)]
                with pytest.raises(ValueError, match=f"`{arg}` has {wrong} entries per point, expected {widths[k]}"):
                    fn(*bad)
        with pytest.raises(ValueError, match="params"):
            fn(*[np.zeros((0, w)) for w in widths], params=np.zeros((0, m.n_params + 1)))
    with pytest.raises(ValueError, match=f"`x` has {m.n_states + 1} entries per point"):
        m.b_beta(np.zeros((0, m.n_states + 1)))


def test_unknown_parameter_names_are_key_errors_and_bad_call_options_value_errors():
    x = np.zeros(TRI.n_states)
    with pytest.raises(KeyError, match="no_such"):
        TRI.b(x, params={"no_such": 1.0})
    with pytest.raises(KeyError, match="no_such"):
        TRI.simulate(1, params={"no_such": 1.0})
    with pytest.raises(ValueError, match="threads"):
        TRI.b(np.zeros((3, TRI.n_states)), threads=0)
    with pytest.raises(ValueError, match="on_singular"):
        TRI.b(x, on_singular="ignore")
    with pytest.raises(ValueError, match="not finite"):
        TRI.simulate(1, initial={"phi": np.nan})
    with pytest.raises(TypeError, match="phi"):
        TRI.simulate(1, initial={"phi": None})
