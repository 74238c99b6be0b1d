"""The vectorised ``%.17g`` of the storage writer gives Python's bytes exactly (the plain loop
is the reference), on every kind of double: each decade, rounding ties and carries, powers of
ten and their neighbours, signed zeros, subnormals, the largest doubles and random bit patterns."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bonemech.io.storage import format_table, read_storage, write_storage


def plain(table) -> bytes:
    return "".join("\t".join("%.17g" % v for v in row) + "\n" for row in np.asarray(table).tolist()).encode()


def _check(values, columns=4):
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    v = v[: v.size - v.size % columns].reshape(-1, columns)
    assert format_table(v) == plain(v)


def _edges():
    out = [0.0, -0.0, 1.0, -1.0, 0.5, 0.1, 0.30000000000000004, 5e-324, -5e-324, 2.2250738585072014e-308,
           1.7976931348623157e308, -1.7976931348623157e308, 1e16, 1e17, 9999999999999999.0, 99999999999999984.0,
           1e-4, 1e-5, 1e-6, 9.9999999999999995e-7, 123456789012345678.0, 2.0 ** 53, 2.0 ** 53 + 2]
    for k in range(-323, 309):
        p = float(f"1e{k}")
        out += [p, np.nextafter(p, 0.0), np.nextafter(p, np.inf), -p]
    return out


def test_every_decade_and_the_neighbours_of_powers_of_ten():
    _check(_edges())


@pytest.mark.parametrize("seed", range(3))
def test_random_values_of_every_magnitude(seed):
    rng = np.random.default_rng(seed)
    n = 50_000
    _check(rng.random(n))  # activations
    _check(rng.standard_normal(n) * 10.0 ** rng.integers(-12, 22, n))  # forces, moments, small reserves
    _check(np.frombuffer(rng.bytes(8 * n), np.float64))  # any double
    _check(np.round(rng.random(n) * 1000, 3))  # decimal-looking times
    _check(rng.integers(0, 2 ** 20, n) / 2.0 ** rng.integers(0, 40, n))  # short binary fractions: exact ties


def test_values_whose_17_digits_are_rounding_ties():
    # 17 significant digits fall exactly half-way for these (their exact binary value ends in 5)
    ties = [2.0 ** 54 + 2.0 ** 2 * k for k in range(1, 2000)] + [k / 2.0 ** 10 for k in range(1, 20000, 7)]
    _check(ties)
    _check([-v for v in ties])


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=60), st.integers(1, 6))
def test_any_finite_table(values, columns):
    _check(values * columns, columns)


def test_one_column_one_row_and_no_rows():
    assert format_table(np.array([[0.25]])) == b"0.25\n"
    assert format_table(np.array([[1.0], [-2.5e-300]])) == b"1\n" + ("%.17g" % -2.5e-300).encode() + b"\n"
    assert format_table(np.zeros((0, 3))) == b""


def test_write_storage_writes_python_formatting_and_reads_back_the_same_doubles(tmp_path):
    rng = np.random.default_rng(7)
    t = 0.5 + 0.001 * np.arange(300)
    d = rng.standard_normal((300, 9)) * 10.0 ** rng.integers(-9, 5, (300, 9))
    d[::7, 3] = 0.0
    p = write_storage(tmp_path / "x.sto", t, [f"c{i}" for i in range(9)], d, name="x")
    text = p.read_bytes()
    body = text[text.index(b"endheader\n") + len(b"endheader\n"):].split(b"\n", 1)[1]
    assert body == plain(np.column_stack([t, d]))
    st_ = read_storage(p)
    assert np.array_equal(st_.time, t) and np.array_equal(st_.data, d)
