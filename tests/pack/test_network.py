"""pack.network: coordination (iterative rattler removal and S4 eq. 33), fabric, stress."""

import numpy as np
import pytest

import emt
import pack
from pack.network import contact_network, rattlers

#: fabric trace and stress identities are sums of the same numbers: round-off only
ROUNDOFF = 1e-12


def test_rattler_removal_is_iterative():
    # grains 0-4: a 5-clique (4 contacts each). Grain 5 touches 0, 1, 6 (3 contacts: rattler). Grain 6
    # touches 0, 1, 2, 5 (4 contacts) but is left with 3 once 5 is removed: a rattler by iteration.
    clique = [(a, b) for a in range(5) for b in range(a + 1, 5)]
    pairs = clique + [(0, 5), (1, 5), (5, 6), (0, 6), (1, 6), (2, 6)]
    i = np.array([a for a, _ in pairs])
    j = np.array([b for _, b in pairs])
    ratt, alive = rattlers(7, i, j)
    assert ratt.tolist() == [False] * 5 + [True, True]
    assert int(alive.sum()) == len(clique)


def test_cascade_of_rattlers():
    # a ring: every grain has 2 contacts -> all rattlers
    i = np.arange(6)
    j = (i + 1) % 6
    ratt, _ = rattlers(6, np.minimum(i, j), np.maximum(i, j))
    assert ratt.all()


def _squeezed_fcc():
    q = pack.lattice("fcc", cells=(2, 2, 2), diameter=1e-3)
    k = 1 - 1e-4
    return pack.PackState(cell=q.cell * k, positions=q.positions * k, radii=q.radii, material=q.material,
                          grains=(emt.GLASS,))


def test_fcc_network():
    net = contact_network(_squeezed_fcc())
    assert net.coordination == 12 and net.coordination_eq33 == 12 and net.rattler_fraction == 0
    assert net.coordination_std == 0


def test_fcc_fabric_is_isotropic():
    net = contact_network(_squeezed_fcc())
    np.testing.assert_allclose(net.fabric, np.eye(3) / 3, atol=ROUNDOFF)


def test_fcc_stress_is_isotropic_and_matches_hertz_sum():
    st = _squeezed_fcc()
    net = contact_network(st)
    f = net.forces[0]
    # S4 eq. 22 for FCC: sigma = (1/V) sum f n (x) l, 6 contacts per grain, l = d n: p = N * 6 * f * d / (3 V)
    d = np.linalg.norm(net.branch[0])
    expected = st.n * 6 * f * d / (3 * st.volume)
    np.testing.assert_allclose(net.stress, expected * np.eye(3), rtol=1e-9, atol=ROUNDOFF * expected)
    assert net.pressure == pytest.approx(expected, rel=1e-9)


def test_eq33_counts_one_contact_grains_as_in_s4():
    # two isolated overlapping spheres in a big box: N_c = 1, N_1 = 2 -> (2 - 2) / (2 - 0 - 2): undefined -> 0
    st = pack.PackState(cell=np.eye(3) * 1e-2, positions=np.array([[0, 0, 0], [0.99e-3, 0, 0]]),
                        radii=np.array([0.5e-3, 0.5e-3]), material=np.array([0, 0]), grains=(emt.GLASS,))
    net = contact_network(st)
    assert net.n_contacts == 1 and net.coordination_eq33 == 0.0 and net.rattler_fraction == 1.0


def test_min_contacts_sets_the_rattler_rule():
    # a ring of 6: 2 contacts each -> rattlers under the d + 1 = 4 rule, active under a 2-contact rule
    i = np.arange(6)
    j = (i + 1) % 6
    ratt4, _ = rattlers(6, np.minimum(i, j), np.maximum(i, j), 4)
    ratt2, _ = rattlers(6, np.minimum(i, j), np.maximum(i, j), 2)
    assert ratt4.all() and not ratt2.any()


def test_bad_min_contacts_is_rejected():
    with pytest.raises(ValueError, match="min_contacts"):
        contact_network(_squeezed_fcc(), min_contacts=0)


#: The one-engine issue's isotropy bound: every deviatoric stress component of an "isotropic" pack below 1e-3 p.
ISOTROPY = 1e-3


def test_frictional_stress_carries_the_tangential_forces():
    """The network stress of a frictional pack is its full contact stress: normal forces alone leave a
    deviator of ~1 % of p that the tangential springs balance (docs/measurements.md)."""
    start = pack.random_pack(n=150, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=1)
    r = pack.compress(start, grains=emt.GLASS, pressure=1e5, protocol="frictional", friction=0.5)
    assert r.converged
    net = contact_network(r.state)
    full = pack.frictional_forces(r.state).stress
    assert np.allclose(net.stress, full, rtol=1e-12, atol=1e-12 * net.pressure)  # same sum, round-off
    dev = np.linalg.eigvalsh(net.stress - net.pressure * np.eye(3))
    assert abs(net.pressure / 1e5 - 1) < ISOTROPY and np.max(np.abs(dev)) < ISOTROPY * net.pressure
    normal_only = np.einsum("c,ca,cb->ab", net.forces, net.branch / np.linalg.norm(net.branch, axis=1)[:, None],
                            net.branch) / r.state.volume
    assert not np.allclose(normal_only, net.stress, rtol=1e-6)  # the springs' share is not negligible
