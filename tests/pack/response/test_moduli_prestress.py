"""pack.moduli defaults to the tangent of the prestressed pack, which is what a strain probe measures.

Frictionless packs (normal springs only) and frictional packs (Mindlin springs, whose rolling mechanisms the
prestressed tangent holds); the strain probe of a frictional pack slides at its Coulomb cone.
"""

import pytest

import emt
import pack

SEED = 12345          # the pack
N_FRICTIONLESS = 2000  # the size
PRESSURE = 1e6        # [Pa] the pressure
#: default linear response against a 1e-7 probe, normal springs only: the issue's bound (a probe that loses or
#: makes no contact agrees to ~1e-5; contact changes at 1e-7 stay far below 1e-2)
PROBE_AGREEMENT = 1e-2
#: the no-slip probe of a frictional pack against the prestressed linear response: the issue's bound
NO_SLIP_AGREEMENT = 0.05
N_FRICTIONAL = 200    # CI size of the frictional checks
FRICTION = 0.5
NO_SLIP = 1e6         # a cone no 1e-7 probe reaches: the springs never slide


@pytest.fixture(scope="module")
def frictionless():
    start = pack.random_pack(n=N_FRICTIONLESS, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=SEED)
    r = pack.compress(start, grains=emt.GLASS, pressure=PRESSURE)
    assert r.converged, r.message
    return r.state


@pytest.fixture(scope="module")
def frictional():
    start = pack.random_pack(n=N_FRICTIONAL, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=1)
    r = pack.compress(start, grains=emt.GLASS, pressure=1e5, protocol="frictional", friction=FRICTION)
    assert r.converged, r.message
    return r.state


def test_default_linear_response_is_what_a_probe_measures(frictionless):
    lr = pack.moduli(frictionless, tangential=False)
    pr = pack.moduli(frictionless, method="strain-probe", tangential=False, strain=1e-7)
    assert lr.geometric_stiffness and lr.converged and pr.converged
    assert lr.bulk == pytest.approx(pr.bulk, rel=PROBE_AGREEMENT)
    assert lr.shear == pytest.approx(pr.shear, rel=PROBE_AGREEMENT)


def test_the_spring_network_without_prestress_is_much_stiffer_in_shear(frictionless):
    """Without the prestress term normal springs give about twice the shear modulus a probe measures (the
    issue's 34.6 against 17.3 MPa): the idealisation has to be asked for by name."""
    spring = pack.moduli(frictionless, tangential=False, geometric_stiffness=False)
    tangent = pack.moduli(frictionless, tangential=False)
    assert spring.shear > 1.5 * tangent.shear


def test_prestressed_moduli_hold_the_rolling_mechanisms(frictional):
    m = pack.moduli(frictional, tangential=True)
    assert m.converged and m.removed.zero_modes > 0 and m.solver == "direct-held"
    spring = pack.moduli(frictional, tangential=True, geometric_stiffness=False)
    # the prestress changes Mindlin-spring moduli by ~overlap / diameter (1e-4 .. 1e-2 here)
    assert m.shear == pytest.approx(spring.shear, rel=1e-2)


def test_no_slip_probe_of_a_frictional_pack_agrees_with_the_linear_response(frictional):
    lr = pack.moduli(frictional, tangential=True)
    pr = pack.moduli(frictional, method="strain-probe", tangential=True, strain=1e-7, friction=NO_SLIP)
    assert pr.converged, pr.residual
    assert sum(p.sliding for p in pr.probes) == 0
    assert pr.bulk == pytest.approx(lr.bulk, rel=NO_SLIP_AGREEMENT)
    assert pr.shear == pytest.approx(lr.shear, rel=NO_SLIP_AGREEMENT)


def test_probe_of_a_frictional_pack_slides_at_its_cone_and_converges(frictional):
    pr = pack.moduli(frictional, method="strain-probe", tangential=True, strain=1e-7)
    assert pr.friction == FRICTION  # the state's contact law
    assert pr.converged and all(p.converged for p in pr.probes)
    assert sum(p.sliding for p in pr.probes) > 0
    lr = pack.moduli(frictional, tangential=True)
    assert pr.shear < lr.shear  # sliding contacts soften the secant response


def test_newton_no_slip_probe_of_a_frictional_pack_holds_its_start_imbalance(frictional):
    """friction=None: the Newton probe with springs that never slide; for a state with stored springs its
    default reference is the dead load (a re-relaxation of the rolling mechanisms is ill-posed)."""
    default = pack.moduli(frictional, method="strain-probe", strain=1e-7, friction=None)
    dead = pack.moduli(frictional, method="strain-probe", strain=1e-7, friction=None, reference="dead-load")
    assert default.converged, default.residual
    assert default.bulk == dead.bulk and default.shear == dead.shear  # same path: the same numbers
    lr = pack.moduli(frictional, tangential=True)
    assert default.bulk == pytest.approx(lr.bulk, rel=NO_SLIP_AGREEMENT)
    assert default.shear == pytest.approx(lr.shear, rel=NO_SLIP_AGREEMENT)
