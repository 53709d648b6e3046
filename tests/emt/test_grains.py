"""Grain and Moduli: presets, validation, isotropic identities."""

import numpy as np
import pytest

from emt import GLASS, HYDRATE, QUARTZ, Grain, Moduli

#: Presets are built from (K, G) through nu; converting back loses only a few ulps.
ROUNDTRIP_RTOL = 1e-12


def test_glass_preset_values():
    # Makse et al. (2004), Phys. Rev. E 70, 061302: G = 29 GPa, nu = 0.2, 2500 kg/m^3.
    assert (GLASS.shear_modulus, GLASS.poisson_ratio, GLASS.density) == (29e9, 0.2, 2500.0)


def test_quartz_preset_reproduces_bulk_and_shear():
    # Mavko et al. (2009) mineral table: K = 36.6 GPa, G = 45 GPa, 2650 kg/m^3.
    assert QUARTZ.bulk_modulus == pytest.approx(36.6e9, rel=ROUNDTRIP_RTOL)
    assert QUARTZ.shear_modulus == 45e9
    assert QUARTZ.density == 2650.0


def test_hydrate_preset_reproduces_helgerud_values():
    # Helgerud et al. (1999), GRL 26, 2021, Table 1: K = 7.9 GPa, G = 3.3 GPa, 900 kg/m^3.
    assert HYDRATE.bulk_modulus == pytest.approx(7.9e9, rel=ROUNDTRIP_RTOL)
    assert HYDRATE.shear_modulus == 3.3e9
    assert HYDRATE.density == 900.0


def test_glass_young_and_bulk_by_hand():
    # E = 2 G (1 + nu) = 2 * 29e9 * 1.2 = 69.6e9; K = E / (3 (1 - 2 nu)) = 69.6e9 / 1.8 = 38.6667e9.
    assert GLASS.young_modulus == pytest.approx(69.6e9, rel=ROUNDTRIP_RTOL)
    assert GLASS.bulk_modulus == pytest.approx(69.6e9 / 1.8, rel=ROUNDTRIP_RTOL)


@pytest.mark.parametrize("kwargs", [
    dict(shear_modulus=29e9, poisson_ratio=0.5, density=2500.0),
    dict(shear_modulus=29e9, poisson_ratio=-1.0, density=2500.0),
    dict(shear_modulus=-1.0, poisson_ratio=0.2, density=2500.0),
    dict(shear_modulus=29e9, poisson_ratio=0.2, density=0.0),
    dict(shear_modulus=float("nan"), poisson_ratio=0.2, density=2500.0),
])
def test_grain_rejects_unphysical_values(kwargs):
    with pytest.raises(ValueError, match="outside the allowed range"):
        Grain(**kwargs)


def test_from_bulk_shear_rejects_negative_bulk():
    with pytest.raises(ValueError, match="bulk_modulus"):
        Grain.from_bulk_shear(-1.0, 45e9, 2650.0)


def test_grain_moduli_match_moduli_identities():
    m = GLASS.moduli
    assert float(m.poisson_ratio) == pytest.approx(GLASS.poisson_ratio, rel=ROUNDTRIP_RTOL)
    assert float(m.young) == pytest.approx(GLASS.young_modulus, rel=ROUNDTRIP_RTOL)


def test_moduli_broadcast_and_index():
    m = Moduli(np.array([1.0, 2.0, 3.0]), 0.5)
    assert m.shear.shape == (3,)
    assert float(m[1].bulk) == 2.0
    assert np.allclose(m.p_wave, m.bulk + 2.0 / 3.0)
