"""Laws: PowerLaw / ConstantLaw values, derivatives, input checks, and the law protocol."""

import numpy as np
import pytest

import emt
import fem

#: Central finite-difference derivative with relative step 1e-6: truncation ~1e-12, round-off ~1e-10.
FD_RTOL = 1e-7
#: Pure arithmetic identities: a few ulps.
EXACT_RTOL = 1e-12


def test_power_law_scales_as_pressure_to_the_exponent():
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1 / 3)
    assert np.isclose(law(8e5).shear, 2 * law(1e5).shear, rtol=EXACT_RTOL, atol=0)


def test_power_law_bulk_follows_constant_poisson_ratio():
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.3, pressure_ref=1e5, exponent=0.5)
    m = law(np.array([1e4, 3e5]))
    assert np.allclose(m.poisson_ratio, 0.3, rtol=EXACT_RTOL, atol=0)


@pytest.mark.parametrize("law", [fem.PowerLaw(50e6, 0.25, 1e5, 1 / 3), fem.PowerLaw(50e6, 0.2, 1e5, 0.5),
                                 fem.ConstantLaw(1e8, 5e7)])
def test_derivative_matches_finite_difference(law):
    p = np.array([2e3, 5e4, 4e5])
    h = 1e-6 * p
    fd_k = (law(p + h).bulk - law(p - h).bulk) / (2 * h)
    fd_g = (law(p + h).shear - law(p - h).shear) / (2 * h)
    d = law.derivative(p)
    assert np.allclose(d.bulk, fd_k, rtol=FD_RTOL, atol=1e-12)
    assert np.allclose(d.shear, fd_g, rtol=FD_RTOL, atol=1e-12)


def test_constant_law_from_young():
    law = fem.ConstantLaw.from_young(young=100e6, poisson_ratio=0.25)
    assert np.isclose(emt.Moduli(law.bulk, law.shear).young, 100e6, rtol=EXACT_RTOL)


@pytest.mark.parametrize("kwargs", [dict(shear_ref=-1.0), dict(poisson_ratio=0.5), dict(pressure_ref=0.0),
                                    dict(exponent=2.5)])
def test_power_law_rejects_bad_parameters(kwargs):
    base = dict(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1 / 3)
    with pytest.raises(ValueError, match=list(kwargs)[0]):
        fem.PowerLaw(**{**base, **kwargs})


def test_law_rejects_negative_pressure():
    with pytest.raises(ValueError, match="pressure"):
        fem.PowerLaw(50e6, 0.25, 1e5, 1 / 3)(-1.0)


def test_pore_fluid_rejects_bad_solid_fraction():
    with pytest.raises(ValueError, match="solid_fraction"):
        fem.PoreFluid(solid_fraction=1.2)
