"""The accuracy-vs-time study returns rows over mesh, order and time step with fitted rates."""

import numpy as np
import pytest

import fem

#: f_1 error of linear elements falls as h^2; the fit on a coarse set may deviate a little.
P1_RATE = 2.0
RATE_TOL = 0.2


def test_small_accuracy_study_rows_and_rates():
    r = fem.accuracy_study(elements=(50, 100, 200), orders=(1,), dt_fractions=(0.9, 0.45),
                           newmark_steps_per_period=(40,), dt_study_elements=200, duration=0.25)
    assert len(r.rows) == 3 + 2 + 1
    assert abs(r.frequency_rates[1] - P1_RATE) < RATE_TOL
    assert all(np.isfinite(row.travel_time_error) and row.wave_time > 0 for row in r.rows)
    assert "err f1" in r.table()


@pytest.mark.slow
def test_default_accuracy_study_rates():
    r = fem.accuracy_study()
    print(r.table())
    assert abs(r.frequency_rates[1] - P1_RATE) < RATE_TOL
    resolved = [row for row in r.rows if row.scheme == "central" and row.elements_per_wavelength > 10]
    assert resolved and all(row.travel_time_error < 1e-2 for row in resolved)
