"""Stiffness tensors: affine sums, lattices, isotropic projections, wave speeds."""

import numpy as np
import pytest

import emt
from emt import GLASS, Moduli
from emt import contact as c

#: Algebraically identical sums along different paths: round-off only.
ROUNDOFF_RTOL = 1e-12
#: Random isotropic normals: the Voigt projection of a sample of M normals differs from the isotropic
#: average by fourth-moment fluctuations of order 1/sqrt(M) (relative); allow 5 standard errors.
RANDOM_NORMALS = 200_000
SAMPLING_RTOL = 5.0 / np.sqrt(RANDOM_NORMALS)
SEED = 20261214
#: Hand-worked values below carry 7 significant digits; a difference such as the fcc C12 keeps about 5-6.
HAND_RTOL = 1e-5


def _lattice_contacts(kind, grain, pressure, diameter):
    """All neighbour normals of one grain (each contact seen from both grains) and the contact stiffnesses
    from emt.contact, with the force fixed by the stress balance p = tr(sigma)/3, sigma = (1/V) sum F l n n."""
    unique, vol_d3, _ = emt.lattice_contacts(kind)
    normals = np.vstack([unique, -unique])               # 12 (fcc) or 6 (sc) neighbour directions
    volume = 2.0 * vol_d3 * diameter**3                  # every pair appears twice: two grains' volume
    force = 3.0 * pressure * volume / (normals.shape[0] * diameter)
    e = c.effective_young_modulus(grain.shear_modulus, grain.poisson_ratio, grain.shear_modulus, grain.poisson_ratio)
    gs = c.effective_shear_modulus(grain.shear_modulus, grain.poisson_ratio, grain.shear_modulus, grain.poisson_ratio)
    r = c.effective_radius(diameter / 2, diameter / 2)
    overlap = (force / (4.0 / 3.0 * e * np.sqrt(r))) ** (2.0 / 3.0)   # invert F = 4/3 E* sqrt(R*) delta^1.5
    assert c.hertz_force(overlap, e, r) == pytest.approx(force, rel=ROUNDOFF_RTOL)
    return normals, diameter - overlap, c.hertz_stiffness(overlap, e, r), c.mindlin_stiffness(overlap, gs, r), volume


@pytest.mark.parametrize("kind", ["fcc", "sc"])
@pytest.mark.parametrize("tangential", [True, False])
@pytest.mark.parametrize("d", [1e-4, 1e-3, 2e-2])   # the closed form does not depend on the diameter
def test_lattice_closed_form_equals_affine_sum_on_its_contacts(kind, tangential, d):
    p = 1e6
    n, length, kn, kt, vol = _lattice_contacts(kind, GLASS, p, d)
    # the closed form takes the branch length equal to d (overlap/d ~ 1e-3 neglected, as in S4 eq. 18)
    c_sum = emt.affine_stiffness(n, d, kn, kt if tangential else 0.0, vol)
    c_closed = emt.lattice_stiffness(kind, GLASS, p, tangential=tangential)
    np.testing.assert_allclose(c_closed, c_sum, rtol=ROUNDOFF_RTOL, atol=ROUNDOFF_RTOL * np.max(c_sum))


@pytest.mark.parametrize("kind", ["fcc", "sc"])
def test_lattice_eightfold_pressure_doubles_stiffness(kind):
    a = emt.lattice_stiffness(kind, GLASS, 1e5)
    b = emt.lattice_stiffness(kind, GLASS, 8e5)
    np.testing.assert_allclose(b, 2 * a, rtol=ROUNDOFF_RTOL)


def test_fcc_without_tangential_obeys_cauchy_relation():
    cf = emt.lattice_stiffness("fcc", GLASS, 1e6, tangential=False)
    assert cf[0, 1] == pytest.approx(cf[3, 3], rel=ROUNDOFF_RTOL)


def test_lattice_unknown_kind_raises():
    with pytest.raises(ValueError, match="kind"):
        emt.lattice_stiffness("bcc", GLASS, 1e6)


def test_random_isotropic_normals_approach_random_pack_emt():
    rng = np.random.default_rng(SEED)
    n = rng.normal(size=(RANDOM_NORMALS, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    d, p, phi, z = 1e-3, 1e6, 0.64, 6.0
    kn, kt = emt.random_pack_contact_stiffness(GLASS, p, phi, z, d)
    volume = RANDOM_NORMALS * np.pi * d**3 / (3.0 * z * phi)      # N_c / V = 3 Z phi / (pi d^3)
    iso = emt.isotropic_moduli(emt.affine_stiffness(n, d, kn, kt, volume)).voigt
    hm = emt.hertz_mindlin_moduli(GLASS, p, phi, z)
    assert iso.bulk == pytest.approx(hm.bulk, rel=SAMPLING_RTOL)
    assert iso.shear == pytest.approx(hm.shear, rel=SAMPLING_RTOL)


def test_affine_sum_counts_each_contact_once():
    n = np.array([[0.0, 0.0, 1.0]])
    one = emt.affine_stiffness(n, 1.0, 3.0, 1.0, 1.0)
    two = emt.affine_stiffness(np.vstack([n, -n]), 1.0, 3.0, 1.0, 1.0)
    np.testing.assert_allclose(two, 2 * one, rtol=ROUNDOFF_RTOL)
    assert one[2, 2] == 3.0      # k_n l^2 / V along the normal


def test_affine_stiffness_is_symmetric():
    rng = np.random.default_rng(SEED)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    cm = emt.affine_stiffness(n, rng.uniform(0.9, 1.1, 50), rng.uniform(1, 2, 50), rng.uniform(0, 1, 50), 3.0)
    np.testing.assert_allclose(cm, cm.T, rtol=ROUNDOFF_RTOL, atol=ROUNDOFF_RTOL * np.max(cm))


def test_affine_stiffness_rejects_non_unit_normals():
    with pytest.raises(ValueError, match="unit"):
        emt.affine_stiffness(np.array([[0.0, 0.0, 2.0]]), 1.0, 1.0, 1.0, 1.0)


def test_affine_stiffness_rejects_negative_stiffness():
    with pytest.raises(ValueError, match="k_n"):
        emt.affine_stiffness(np.eye(3), 1.0, -1.0, 1.0, 1.0)


def test_voigt_convention_isotropic_c44_is_shear_modulus():
    cm = emt.isotropic_stiffness(Moduli(5e9, 3e9))
    assert cm[3, 3] == 3e9 and cm[0, 0] == 5e9 + 4e9 and cm[0, 1] == 5e9 - 2e9


def test_voigt_tensor_roundtrip():
    cm = emt.lattice_stiffness("fcc", GLASS, 1e6)
    np.testing.assert_array_equal(emt.tensor_to_voigt(emt.voigt_to_tensor(cm)), cm)


def test_isotropic_moduli_of_isotropic_tensor_all_agree():
    m = Moduli(5e9, 3e9)
    r = emt.isotropic_moduli(emt.isotropic_stiffness(m))
    for avg in (r.voigt, r.reuss, r.hill):
        assert (avg.bulk, avg.shear) == pytest.approx((m.bulk, m.shear), rel=ROUNDOFF_RTOL)


def test_voigt_bounds_reuss_for_anisotropic_lattice():
    r = emt.isotropic_moduli(emt.lattice_stiffness("fcc", GLASS, 1e6))
    assert r.voigt.shear > r.hill.shear > r.reuss.shear > 0


def test_reuss_shear_of_floppy_lattice_is_zero():
    # frictionless simple cubic: C44 = 0 (a floppy shear mode), bulk is still finite
    r = emt.isotropic_moduli(emt.lattice_stiffness("sc", GLASS, 1e6, tangential=False))
    assert r.reuss.shear == 0.0
    assert r.reuss.bulk > 0.0


def test_wave_speeds_s4_eq11_by_hand():
    # V_P = sqrt((5e9 + 4e9) / 2000) = 2121.320 m/s, V_S = sqrt(3e9 / 2000) = 1224.745 m/s
    vp, vs = emt.wave_speeds(Moduli(5e9, 3e9), 2000.0)
    assert (vp, vs) == pytest.approx((2121.320, 1224.745), rel=HAND_RTOL)


def test_wave_speeds_reject_non_positive_density():
    with pytest.raises(ValueError, match="density"):
        emt.wave_speeds(Moduli(5e9, 3e9), 0.0)


def test_christoffel_on_isotropic_tensor_gives_wave_speeds():
    m, rho = Moduli(4e8, 2.5e8), 1600.0
    direction = np.array([0.3, -0.5, 0.81])
    r = emt.christoffel_speeds(emt.isotropic_stiffness(m), rho, direction)
    vp, vs = emt.wave_speeds(m, rho)
    np.testing.assert_allclose(r.speeds, [vp, vs, vs], rtol=ROUNDOFF_RTOL)
    # the fastest mode is longitudinal
    assert abs(abs(r.polarisations[0] @ r.direction) - 1.0) < ROUNDOFF_RTOL


def test_christoffel_on_cubic_lattice_along_axis():
    cm, rho = emt.lattice_stiffness("fcc", GLASS, 1e6), 1850.0
    r = emt.christoffel_speeds(cm, rho, (0, 0, 1))
    np.testing.assert_allclose(r.speeds, np.sqrt([cm[2, 2] / rho, cm[3, 3] / rho, cm[3, 3] / rho]), rtol=ROUNDOFF_RTOL)


def test_christoffel_rejects_zero_direction():
    with pytest.raises(ValueError, match="direction"):
        emt.christoffel_speeds(emt.isotropic_stiffness(Moduli(1.0, 1.0)), 1.0, (0, 0, 0))


def test_fcc_lattice_glass_by_hand():
    # F/d^2 = p / (2 sqrt 2) = 3.535534e5 Pa; (delta/d)^(3/2) = 1.5 (1 - nu) F/d^2 / G = 1.462980e-5;
    # ln -> -11.132450, /3 -> exp = (delta/d)^(1/2) = 2.445750e-2; k_n/d = 29e9 * 2.445750e-2 / 0.8
    # = 8.865844e8 Pa, k_t/d = 2 * 29e9 * 2.445750e-2 / 1.8 = 7.880750e8 Pa; C11 = sqrt2 (k_n + k_t)/d
    # = 2.368334e9, C12 = (k_n - k_t)/(sqrt2 d) = 6.965659e7, C44 = (k_n + k_t)/(sqrt2 d) = 1.184166e9 [Pa]
    # (S4 eq. 27 on the 6 fcc contact directions).
    cf = emt.lattice_stiffness("fcc", GLASS, 1e6)
    assert (cf[0, 0], cf[0, 1], cf[3, 3]) == pytest.approx((2.368334e9, 6.965659e7, 1.184166e9), rel=HAND_RTOL)
