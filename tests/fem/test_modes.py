"""Modal analysis against closed forms: uniform and power-law (G ∝ depth^m) shear beams."""

import numpy as np
import pytest

import fem

#: Issue 5 acceptance: uniform column within 0.1 %, power-law columns within 0.5 %, on a converged mesh.
UNIFORM_RTOL = 1e-3
POWER_LAW_RTOL = 5e-3
#: Linear elements converge as h^2 in frequency (eigenvalue error ~ h^{2p}, p = 1); the fit may deviate a bit.
P1_RATE = 2.0
RATE_TOL = 0.15


def shear_frequencies(md):
    return md.frequencies[np.array(md.kinds) == "shear"]


def power_law_case(exponent, elements, order):
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=exponent)
    col = fem.Column(height=20.0, law=law, density=2000.0, elements=elements, order=order, min_confining_stress=10.0)
    md = fem.modes(fem.geostatic(col), k=2)
    p_base = fem.exact.constant_poisson_mean_stress(col, col.height, 0.25)
    exact = fem.exact.power_law_column_frequency(float(np.sqrt(law(p_base).shear / 2000.0)), 20.0, exponent)
    return shear_frequencies(md)[0], exact


def test_uniform_column_frequencies_are_odd_multiples_of_quarter_wavelength():
    law = fem.ConstantLaw(bulk=100e6, shear=50e6)
    col = fem.Column(height=20.0, law=law, density=2000.0, elements=100, order=2)
    f = shear_frequencies(fem.modes(fem.geostatic(col), k=8))[:4]
    exact = fem.exact.uniform_column_frequencies(np.sqrt(50e6 / 2000.0), 20.0, 4)
    assert np.allclose(f, exact, rtol=UNIFORM_RTOL, atol=0)


def test_compression_modes_are_told_apart_from_shear_modes():
    law = fem.ConstantLaw(bulk=100e6, shear=50e6)
    col = fem.Column(height=20.0, law=law, density=2000.0, elements=50, order=2)
    md = fem.modes(fem.geostatic(col), k=6)
    comp = md.frequencies[np.array(md.kinds) == "compression"]
    exact_p = fem.exact.uniform_column_frequencies(np.sqrt((100e6 + 4 / 3 * 50e6) / 2000.0), 20.0, comp.size)
    assert np.allclose(comp, exact_p, rtol=UNIFORM_RTOL)


@pytest.mark.parametrize("exponent", [1 / 3, 1 / 2])
def test_power_law_column_fundamental_frequency(exponent):
    f1, exact = power_law_case(exponent, elements=100, order=2)
    assert abs(f1 / exact - 1) < POWER_LAW_RTOL


def test_hertzian_column_frequency_error_converges_at_second_order_for_linear_elements():
    elements = np.array([25, 50, 100, 200])
    err = np.array([abs(np.divide(*power_law_case(1 / 3, n, 1)) - 1) for n in elements])
    rate = np.polyfit(np.log(20.0 / elements), np.log(err), 1)[0]
    assert abs(rate - P1_RATE) < RATE_TOL


@pytest.mark.parametrize("dim", [2, 3])
def test_multidimensional_uniform_column_has_the_1d_shear_modes(dim):
    law = fem.ConstantLaw(bulk=100e6, shear=50e6)
    col = fem.Column(height=20.0, law=law, density=2000.0, dim=dim, elements=40, order=2, lateral_elements=1)
    f = shear_frequencies(fem.modes(fem.geostatic(col), k=4))[0]
    assert np.isclose(f, np.sqrt(50e6 / 2000.0) / 80.0, rtol=UNIFORM_RTOL)


def test_bad_mode_count_is_rejected():
    col = fem.Column(height=20.0, law=fem.ConstantLaw(1e8, 5e7), density=2000.0, elements=3)
    with pytest.raises(ValueError, match="k = "):
        fem.modes(fem.geostatic(col), k=50)


def test_modes_of_an_unconverged_state_are_refused():
    col = fem.Column(height=20.0, law=fem.PowerLaw(50e6, 0.25, 1e5, 1 / 3), density=2000.0, elements=10)
    with pytest.raises(ValueError, match="did not converge"):
        fem.modes(fem.geostatic(col, load_steps=1, max_iterations=1), k=1)


def test_modes_are_bit_reproducible():
    """Same column twice -> identical frequencies (fixed Lanczos start vector; exact equality intended)."""
    import fem as _fem

    law = _fem.ConstantLaw(bulk=1e8, shear=5e7)
    col = _fem.Column(height=10.0, law=law, density=2000.0, dim=1, elements=40, order=1)
    a = _fem.modes(_fem.geostatic(col), k=4).frequencies
    b = _fem.modes(_fem.geostatic(col), k=4).frequencies
    assert np.array_equal(a, b)
