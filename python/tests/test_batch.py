"""Batches: an (N, n) argument gives (N, ...) outputs whose row i equals the single call on row i, for every function of every
model; 1-D arguments are shared by all rows; the thread count does not change a bit; the GIL is released during a batch."""

import threading
import time

import numpy as np
import pytest

import feedlin

from helpers import arguments

# More rows than two threads' minimum chunk (1024 rows each, python/src/batch.rs), so the batch really is split across threads.
ROWS = 2100
# Rows compared one by one with the single call: a spread, and both sides of every chunk boundary for 2 and 3 threads.
CHECKED = sorted(set(range(0, ROWS, 13)) | {ROWS // 2 - 1, ROWS // 2, ROWS // 2 + 1, 699, 700, 701, 1399, 1400, 1401, ROWS - 1})


@pytest.mark.parametrize("name", feedlin.models())
def test_batched_rows_equal_single_calls_for_every_function(name):
    m = feedlin.model(name)
    rng = np.random.default_rng(len(name))
    for f in m.functions:
        fn = getattr(m, f)
        args = arguments(m, f, rng, rows=ROWS)
        batch, refused = fn(*args, on_singular="nan")
        assert refused.shape == (ROWS,)
        outs = batch if isinstance(batch, tuple) else (batch,)
        for k, out in enumerate(outs):
            shape = fn.shape[k] if isinstance(batch, tuple) else fn.shape
            assert out.shape == (ROWS, *shape), f
        for i in CHECKED:
            single, r = fn(*[a[i] for a in args], on_singular="nan")
            assert r == refused[i]
            singles = single if isinstance(single, tuple) else (single,)
            for out, s in zip(outs, singles):
                np.testing.assert_array_equal(out[i], s, err_msg=f"{name}.{f} row {i}")


def test_one_point_arguments_are_shared_by_every_row():
    m = feedlin.model("trirotor")
    rng = np.random.default_rng(3)
    x = rng.uniform(-0.5, 0.5, (ROWS, m.n_states))
    v = rng.uniform(-1, 1, m.n_outputs)
    np.testing.assert_array_equal(m.law(x, v), m.law(x, np.tile(v, (ROWS, 1))))
    p = m.params(M=1.2 * m.param_defaults["M"])
    np.testing.assert_array_equal(m.b(x, params=p), m.b(x, params=np.tile(p, (ROWS, 1))))


def test_parameters_per_row_equal_single_calls_with_those_parameters():
    m = feedlin.model("two_link_arm")
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (ROWS, m.n_states))
    p = np.array(m.params()) * rng.uniform(0.8, 1.2, (ROWS, m.n_params))
    b, beta = m.b_beta(x, params=p)
    for i in CHECKED:
        bi, betai = m.b_beta(x[i], params=p[i])
        np.testing.assert_array_equal(b[i], bi)
        np.testing.assert_array_equal(beta[i], betai)


def test_thread_count_does_not_change_the_results():
    m = feedlin.model("trirotor")
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.5, 0.5, (5000, m.n_states))
    xa = rng.uniform(0.5, 1.5, (5000, m.n_actuator_states))
    v = rng.uniform(-1, 1, m.n_outputs)
    np.testing.assert_array_equal(m.full_law(x, xa, v, threads=1), m.full_law(x, xa, v))
    np.testing.assert_array_equal(m.full_law(x, xa, v, threads=1), m.full_law(x, xa, v, threads=7))


def test_strided_and_integer_inputs_are_read_as_their_values():
    m = feedlin.model("trirotor")
    rng = np.random.default_rng(6)
    wide = rng.uniform(-0.5, 0.5, (300, 2 * m.n_states))
    strided = wide[:, ::2]
    np.testing.assert_array_equal(m.b(strided), m.b(np.ascontiguousarray(strided)))
    np.testing.assert_array_equal(m.b(list(range(m.n_states))), m.b(np.arange(m.n_states, dtype=float)))


def test_a_batch_releases_the_gil():
    m = feedlin.model("trirotor")
    n = 300_000
    x = np.random.default_rng(7).uniform(-0.5, 0.5, (n, m.n_states))
    started = threading.Event()
    took = {}

    def work():
        started.set()
        t0 = time.perf_counter()
        m.law(x, np.zeros(m.n_outputs), threads=1)
        took["s"] = time.perf_counter() - t0

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    ticks = 0
    t0 = time.perf_counter()
    while t.is_alive():
        ticks += 1
    spun = time.perf_counter() - t0
    t.join()
    # With the GIL held for the whole call, this thread could not run until the call returned; it ran for most of it.
    assert spun > 0.5 * took["s"] and ticks > 1000, (ticks, spun, took)
