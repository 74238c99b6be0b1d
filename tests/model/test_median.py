"""``bonemech.model.splines.median`` is ``np.median`` bit for bit (it only spares the import of
numpy.ma that the first ``np.median`` of a process costs)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bonemech.model.splines import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 11, 999, 1000, 1500])
def test_median_is_numpys_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for scale in (1e-3, 1.0, 1e6):
        x = rng.standard_normal(n) * scale
        assert median(x) == float(np.median(x))
        steps = np.round(rng.random(n), 3) + 1e-3  # repeated values, as time steps are
        assert median(steps) == float(np.median(steps))


def test_nan_and_empty_follow_numpy():
    assert np.isnan(median(np.array([1.0, np.nan, 2.0])))
    with pytest.warns(RuntimeWarning):
        assert np.isnan(median(np.array([])))


def test_median_does_not_import_numpy_ma():
    code = "import sys, numpy as np\nfrom bonemech.model.splines import median\nmedian(np.arange(6.0))\nprint('numpy.ma' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"
