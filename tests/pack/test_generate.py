"""pack.generate: random loose packs and touching lattices."""

import numpy as np
import pytest

import emt
import pack
from pack.network import contact_network

SEED = 11
#: solid fraction is set by the box size: exact up to floating-point round-off
ROUNDOFF = 1e-12


def test_same_seed_gives_identical_pack():
    a = pack.random_pack(n=50, seed=SEED)
    b = pack.random_pack(n=50, seed=SEED)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.radii, b.radii)


def test_different_seed_gives_different_pack():
    a = pack.random_pack(n=50, seed=SEED)
    b = pack.random_pack(n=50, seed=SEED + 1)
    assert not np.array_equal(a.positions, b.positions)


@pytest.mark.parametrize("distribution", ["uniform", "lognormal", "binary"])
def test_diameters_stay_in_range(distribution):
    p = pack.random_pack(n=500, diameters=(0.2e-3, 2e-3), distribution=distribution, seed=SEED)
    d = 2 * p.radii
    assert d.min() >= 0.2e-3 and d.max() <= 2e-3


def test_binary_has_two_sizes_in_given_fraction():
    p = pack.random_pack(n=100, diameters=(1e-3, 3e-3), distribution="binary", large_fraction=0.3, seed=SEED)
    assert sorted(set(np.round(2 * p.radii, 12))) == [1e-3, 3e-3]
    assert int((2 * p.radii > 2e-3).sum()) == 30


def test_requested_solid_fraction():
    p = pack.random_pack(n=200, seed=SEED, solid_fraction=0.25)
    assert p.solid_fraction == pytest.approx(0.25, rel=ROUNDOFF)


def test_material_fractions_are_exact_counts():
    p = pack.random_pack(n=100, seed=SEED, grains=(emt.GLASS, emt.HYDRATE), material_fractions=(0.7, 0.3))
    assert int((p.material == 1).sum()) == 30 and len(p.grains) == 2


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n=0), "n"),
        (dict(diameters=(-1e-3, 1e-3)), "diameters"),
        (dict(diameters=(0.1e-3, 2e-3)), "size ratio"),
        (dict(distribution="gamma"), "distribution"),
        (dict(solid_fraction=1.2), "solid_fraction"),
        (dict(grains=(emt.GLASS,), material_fractions=(0.5, 0.5)), "material_fractions"),
    ],
)
def test_bad_random_pack_input_names_the_value(kwargs, name):
    with pytest.raises(ValueError, match=name):
        pack.random_pack(**{"n": 10, **kwargs})


@pytest.mark.parametrize("kind, z, phi", [("fcc", 12, np.pi / (3 * np.sqrt(2))), ("sc", 6, np.pi / 6)])
def test_lattice_solid_fraction(kind, z, phi):
    q = pack.lattice(kind, cells=(3, 3, 3), diameter=1e-3)
    assert q.solid_fraction == pytest.approx(phi, rel=ROUNDOFF)


@pytest.mark.parametrize("kind, z", [("fcc", 12), ("sc", 6)])
def test_slightly_squeezed_lattice_has_lattice_coordination(kind, z):
    q = pack.lattice(kind, cells=(3, 3, 3), diameter=1e-3)
    squeeze = 1 - 1e-6  # any strain much smaller than 1 makes every nearest-neighbour pair overlap
    q2 = pack.PackState(cell=q.cell * squeeze, positions=q.positions * squeeze, radii=q.radii, material=q.material,
                        grains=q.grains)
    net = contact_network(q2)
    assert np.all(net.contacts_per_grain == z) and net.coordination == z


def test_single_cell_fcc_finds_contacts_through_images():
    q = pack.lattice("fcc", cells=(1, 1, 1), diameter=1e-3)
    squeeze = 1 - 1e-6
    q2 = pack.PackState(cell=q.cell * squeeze, positions=q.positions * squeeze, radii=q.radii, material=q.material,
                        grains=q.grains)
    net = contact_network(q2)
    assert np.all(net.contacts_per_grain == 12)


def test_radius_disorder_is_bounded_and_seeded():
    a = pack.lattice("fcc", cells=(2, 2, 2), radius_disorder=0.01, seed=SEED)
    b = pack.lattice("fcc", cells=(2, 2, 2), radius_disorder=0.01, seed=SEED)
    assert np.array_equal(a.radii, b.radii)
    assert np.all(np.abs(a.radii / 0.5e-3 - 1) <= 0.01)


@pytest.mark.parametrize("kwargs, name", [(dict(kind="hcp"), "kind"), (dict(cells=(0, 1, 1)), "cells"),
                                          (dict(diameter=-1.0), "diameter"), (dict(radius_disorder=0.7), "radius_disorder")])
def test_bad_lattice_input_names_the_value(kwargs, name):
    with pytest.raises(ValueError, match=name):
        pack.lattice(**kwargs)
