"""Frictional packs of the one engine: the isotropic target, phi and Z against the literature, probe convergence.

Glass beads (d = 0.9-1.1 mm uniform), ``pack.compress(..., protocol="frictional", friction=mu)`` with the
protocol's defaults. Prints JSON lines:

- ``target``: N = 1000, mu = 0.5, 100 kPa (seed 1): converged, residual, |p - p_target| / p_target, the largest
  deviatoric stress eigenvalue over p (from ``pack.contact_network``'s contact stress, normal and tangential
  forces; and of the normal forces alone), Z over non-rattlers and phi, steps and wall time;
- ``table``: phi and Z (non-rattlers, the state's rattler rule) at 10 kPa for mu = 0.1, 0.3, 0.5, 1 and each
  seed, beside Agnolin & Roux 2007 (Phys. Rev. E 76, 061302: beads compressed with mu = 0.3 from a granular gas,
  rigid limit Phi ~ 0.593, z* ~ 4.5). Silbert 2010 (Soft Matter 6, 2918) gives the trend the table should
  follow: with rising mu, phi at jamming falls from random close packing (~0.64) towards random loose packing
  (~0.55) and Z from ~6 towards ~4, most of the change between mu = 0.1 and 1;
- ``probe``: a 500-grain pack (mu 0.5, 100 kPa): the linear response (mechanisms held), a 1e-7 strain probe
  without sliding and one with sliding at the state's cone: moduli, converged flags, wall times.

Wall times are on a possibly shared 2-core machine; nothing is asserted (the tests assert the behaviour).
    python benchmarks/pack_frictional.py [--n 1000] [--table-n 1000] [--seeds 1 2] [--no-table] [--no-probe]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import emt
import pack

#: Coulomb coefficient of the no-slip probe: a cone no 1e-7 probe reaches (the relaxation engine, springs never
#: slide; tests/pack/response/test_moduli_prestress.py NO_SLIP).
NO_SLIP = 1e6

#: Agnolin & Roux 2007 (module docstring): mu -> (Phi, z*) of their frictional compression, rigid limit.
AGNOLIN_ROUX = {0.3: (0.593, 4.5)}


def frictional(n: int, mu: float, pressure: float, seed: int):
    start = pack.random_pack(n=n, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=seed)
    t = time.perf_counter()
    r = pack.compress(start, grains=emt.GLASS, pressure=pressure, protocol="frictional", friction=mu)
    return r, time.perf_counter() - t


def target_row(n: int) -> dict:
    r, wall = frictional(n, 0.5, 1e5, 1)
    net = pack.contact_network(r.state)
    p = net.pressure  # the full contact stress (normal + tangential forces), compression positive
    dev = np.linalg.eigvalsh(net.stress - p * np.eye(3))
    length = np.linalg.norm(net.branch, axis=1)[:, None]
    normal_only = np.einsum("c,ca,cb->ab", net.forces, net.branch / length, net.branch) / r.state.volume
    dev_n = np.linalg.eigvalsh(normal_only - np.trace(normal_only) / 3.0 * np.eye(3))
    return dict(kind="target", n=n, friction=0.5, pressure_target=1e5, converged=bool(r.converged),
                residual=float(r.residual), mean_stress_error=abs(float(r.pressure) - 1e5) / 1e5,
                network_mean_stress_error=abs(p - 1e5) / 1e5, max_deviatoric_over_p=float(np.max(np.abs(dev)) / p),
                normal_forces_only_deviatoric_over_p=float(np.max(np.abs(dev_n)) / p),
                engine_deviatoric=float(r.deviatoric_stress), coordination=float(net.coordination),
                rattler_fraction=float(net.rattler_fraction), solid_fraction=float(r.solid_fraction),
                steps=int(r.iterations), wall_time_s=round(wall, 2))


def table_rows(n: int, seeds) -> list[dict]:
    rows = []
    for mu in (0.1, 0.3, 0.5, 1.0):
        for seed in seeds:
            r, wall = frictional(n, mu, 1e4, seed)
            net = pack.contact_network(r.state)
            rows.append(dict(kind="table", n=n, friction=mu, seed=seed, pressure=1e4, converged=bool(r.converged),
                             solid_fraction=round(float(r.solid_fraction), 4),
                             coordination=round(float(net.coordination), 3),
                             rattler_fraction=round(float(net.rattler_fraction), 3),
                             agnolin_roux_phi_z=AGNOLIN_ROUX.get(mu),
                             wall_time_s=round(wall, 2)))
            print(json.dumps(rows[-1]), flush=True)
    return rows


def probe_row(n: int) -> dict:
    r, _ = frictional(n, 0.5, 1e5, 1)
    out = dict(kind="probe", n=n, friction=0.5, pressure=1e5)
    for name, kw in (("linear_response", dict()),
                     ("probe_no_slip", dict(method="strain-probe", strain=1e-7, friction=NO_SLIP)),
                     ("probe_sliding", dict(method="strain-probe", strain=1e-7))):
        t = time.perf_counter()
        m = pack.moduli(r.state, tangential=True, **kw)
        out[name] = dict(bulk_MPa=round(m.bulk / 1e6, 3), shear_MPa=round(m.shear / 1e6, 3),
                         converged=bool(m.converged), residual=float(m.residual), solver=m.solver,
                         wall_time_s=round(time.perf_counter() - t, 2))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="grains of the target case")
    ap.add_argument("--table-n", type=int, default=1000, help="grains of the 10 kPa table")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--probe-n", type=int, default=500)
    ap.add_argument("--no-table", action="store_true")
    ap.add_argument("--no-probe", action="store_true")
    a = ap.parse_args()
    pack.warm_up()  # compilation is not part of any figure
    print(json.dumps(target_row(a.n)), flush=True)
    if not a.no_table:
        table_rows(a.table_n, a.seeds)
    if not a.no_probe:
        print(json.dumps(probe_row(a.probe_n)), flush=True)


if __name__ == "__main__":
    main()
