"""Time-domain waves: Ricker source, travel times vs the integral of dz/V, schemes, absorbing base."""

import numpy as np
import pytest

import fem

POWER = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1 / 3)
#: Issue 5 acceptance: picked travel times within 1 % of the integral of dz/V once the pulse is resolved.
TRAVEL_RTOL = 1e-2
#: A resolved uniform column has no pick bias: 0.1 % (dispersion of ~15 P2 elements per wavelength).
UNIFORM_TRAVEL_RTOL = 1e-3
RECEIVERS = [10.0, 15.0, 19.0]
#: Late-time amplitude / direct-pulse amplitude. Lysmer-Kuhlemeyer dashpots are exact at normal
#: incidence, so with them only discretisation leaves a reflection (observed 0.7 %; 2 % bound); a fixed
#: base reflects the whole pulse (ratio ~1; more than half required).
ABSORBED_REFLECTION = 0.02
FIXED_REFLECTION = 0.5


@pytest.fixture(scope="module")
def hertz_state():
    col = fem.Column(height=20.0, law=POWER, density=2000.0, elements=400, order=1, surcharge=2e4)
    return fem.geostatic(col)


def test_ricker_peaks_at_its_delay():
    r = fem.Ricker(frequency=25.0, amplitude=3.0)
    t = np.linspace(0, 0.2, 20001)
    assert np.isclose(t[np.argmax(r(t))], r.peak_time, atol=1e-5) and np.isclose(r(r.peak_time), 3.0)


@pytest.mark.parametrize("kind, frequency", [("S", 80.0), ("P", 120.0)])
def test_travel_times_match_integral_of_slowness(hertz_state, kind, frequency):
    w = fem.propagate(hertz_state, fem.Ricker(frequency=frequency), RECEIVERS, duration=0.25, kind=kind)
    assert np.all(w.picked) and np.all(np.abs(w.relative_errors) < TRAVEL_RTOL)


def test_uniform_column_travel_time_is_depth_over_speed():
    col = fem.Column(height=20.0, law=fem.ConstantLaw(1e8, 5e7), density=2000.0, elements=100, order=2)
    w = fem.propagate(fem.geostatic(col), fem.Ricker(frequency=40.0), RECEIVERS, duration=0.3)
    exact = np.asarray(RECEIVERS) / np.sqrt(5e7 / 2000.0)
    assert np.allclose(w.arrival_times, exact, rtol=UNIFORM_TRAVEL_RTOL)


def test_travel_time_error_falls_with_elements_per_wavelength():
    errors, epw = [], []
    for n in (100, 200, 400):
        col = fem.Column(height=20.0, law=POWER, density=2000.0, elements=n, order=1, surcharge=2e4)
        w = fem.propagate(fem.geostatic(col), fem.Ricker(frequency=80.0), [19.0], duration=0.25)
        errors.append(abs(w.relative_errors[0]))
        epw.append(w.elements_per_wavelength)
    assert epw[0] < epw[1] < epw[2] and errors[0] > errors[1] > errors[2]


def test_newmark_and_central_differences_agree(hertz_state):
    src = fem.Ricker(frequency=80.0)
    a = fem.propagate(hertz_state, src, RECEIVERS, duration=0.25, scheme="central")
    b = fem.propagate(hertz_state, src, RECEIVERS, duration=0.25, scheme="newmark", dt=1.0 / (40 * 80.0))
    assert np.allclose(a.arrival_times, b.arrival_times, rtol=TRAVEL_RTOL)


def test_explicit_time_step_above_stability_limit_is_rejected(hertz_state):
    dt_crit = fem.stable_time_step(hertz_state)
    with pytest.raises(ValueError, match="dt = "):
        fem.propagate(hertz_state, fem.Ricker(80.0), RECEIVERS, duration=0.1, dt=1.01 * dt_crit)


def test_absorbing_base_removes_the_base_reflection():
    # uniform column: the pulse reaches the base at 20/158 s; afterwards only the reflection can arrive
    col = fem.Column(height=20.0, law=fem.ConstantLaw(1e8, 5e7), density=2000.0, elements=100, order=1)
    s = fem.geostatic(col)
    late = []
    for absorbing in (True, False):
        w = fem.propagate(s, fem.Ricker(frequency=40.0), [10.0], duration=0.4, absorbing_base=absorbing)
        after = w.times > 10.0 / np.sqrt(5e7 / 2000.0) + 3.0 / 40.0 + 0.0375   # direct pulse fully past
        late.append(np.max(np.abs(w.traces[0][after])) / np.max(np.abs(w.traces[0])))
    print("late / direct amplitude (absorbing, fixed):", late)
    assert late[0] < ABSORBED_REFLECTION and late[1] > FIXED_REFLECTION


def test_pick_is_flagged_when_the_pulse_has_not_arrived(hertz_state):
    w = fem.propagate(hertz_state, fem.Ricker(frequency=80.0), [19.0], duration=0.05)
    assert not w.picked[0] and np.isnan(w.relative_errors[0])


@pytest.mark.parametrize("kind", ["S", "P"])
def test_plane_strain_column_reproduces_1d_arrivals(kind):
    common = dict(height=20.0, law=POWER, density=2000.0, elements=200, order=1, surcharge=2e4)
    one = fem.geostatic(fem.Column(dim=1, **common))
    two = fem.geostatic(fem.Column(dim=2, lateral_elements=2, **common))
    src = fem.Ricker(frequency=60.0)
    a = fem.propagate(one, src, RECEIVERS, duration=0.25, kind=kind)
    b = fem.propagate(two, src, RECEIVERS, duration=0.25, kind=kind, dt=a.dt)
    # periodic sides: the 2D column moves as the 1D one, so the same discrete arrivals
    assert np.allclose(b.arrival_times, a.arrival_times, rtol=1e-9)
