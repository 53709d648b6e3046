"""Moduli of a prestressed pack: the spring network's stiffness against the tangent a strain probe measures.

The frictionless 2000-grain glass pack at 1 MPa (diameters 0.9-1.1 mm uniform, seed 12345) of the "numbers a
user can trust" issue: K and G by linear response without the prestress (geometric) term, with it (the
default), and by a 1e-7 strain probe, for normal springs only and with Mindlin springs; and the 500-grain
frictional pack (mu 0.5, 100 kPa, seed 1): linear response with the mechanisms held, a no-slip probe and a
sliding probe. Prints one JSON line per pack; nothing is asserted (the tests do).
    python benchmarks/pack_prestress.py [--n 2000] [--frictional-n 500]
"""

from __future__ import annotations

import argparse
import json
import time

import emt
import pack

#: Coulomb coefficient of the no-slip probe: a cone no 1e-7 probe reaches (the relaxation engine, springs never
#: slide; tests/pack/response/test_moduli_prestress.py NO_SLIP).
NO_SLIP = 1e6


def _row(m, t) -> dict:
    return dict(bulk_MPa=round(m.bulk / 1e6, 3), shear_MPa=round(m.shear / 1e6, 3), converged=bool(m.converged),
                residual=float(m.residual), solver=m.solver, wall_time_s=round(t, 2))


def _timed(state, **kw) -> dict:
    t = time.perf_counter()
    m = pack.moduli(state, **kw)
    return _row(m, time.perf_counter() - t)


def frictionless(n: int) -> dict:
    start = pack.random_pack(n=n, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=12345)
    r = pack.compress(start, grains=emt.GLASS, pressure=1e6)
    out = dict(kind="frictionless", n=n, pressure=1e6, converged=bool(r.converged), compress_s=round(r.wall_time, 2))
    for springs, tangential in (("normal", False), ("mindlin", True)):
        out[springs] = dict(
            spring_network=_timed(r.state, tangential=tangential, geometric_stiffness=False),
            prestressed=_timed(r.state, tangential=tangential),
            probe=_timed(r.state, tangential=tangential, method="strain-probe", strain=1e-7))
    return out


def frictional(n: int) -> dict:
    start = pack.random_pack(n=n, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=1)
    r = pack.compress(start, grains=emt.GLASS, pressure=1e5, protocol="frictional", friction=0.5)
    m = pack.moduli(r.state)
    return dict(kind="frictional", n=n, friction=0.5, pressure=1e5, converged=bool(r.converged),
                mechanisms=int(m.removed.zero_modes),
                prestressed=_timed(r.state),
                probe_no_slip=_timed(r.state, method="strain-probe", strain=1e-7, friction=NO_SLIP),
                probe_sliding=_timed(r.state, method="strain-probe", strain=1e-7))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--frictional-n", type=int, default=500)
    a = ap.parse_args()
    pack.warm_up()  # compilation is not part of any figure
    print(json.dumps(frictionless(a.n)), flush=True)
    print(json.dumps(frictional(a.frictional_n)), flush=True)


if __name__ == "__main__":
    main()
