"""Example 20: hydrate dissociation in a quartz sand — moduli before and after, next to EMT.

A random pack of quartz grains holds methane-hydrate grains that take a share S_h of the pore volume
and carry load (validation.hydrate). Relaxed at effective pressure p' (Hertz–Mindlin contacts, the
quasi-static equilibrium of S4 eqs. 20-22), the hydrate then dissociates: its grains are removed and the
pore pressure rises by Delta u, so the frame re-relaxes at p' - Delta u. For every S_h the table gives
phi, Z, K, G of the pack and the Hertz–Mindlin / Walton-smooth EMT moduli at the same p', phi and Z.

Run: ``python examples/ex20_hydrate_dissociation.py [--n 300] [--saturations 0 0.1 0.2 0.3 0.4]``.
"""

from __future__ import annotations

import argparse

from validation.hydrate import HydrateSpec, dissociation_study, format_rows


def run(n: int = 300, saturations=(0.0, 0.1, 0.2, 0.3, 0.4), effective_pressure: float = 1e6,
        pore_pressure_rise: float = 5e5, seed: int = 1, force_tol: float = 1e-8, protocol: str = "frictionless",
        solid_fraction: float = 0.64):
    """The dissociation study of this example (returns ``validation.hydrate.DissociationStudyResult``).

    Parameters
    ----------
    n : int
        Quartz grains per pack [-].
    saturations : sequence of float
        Hydrate saturations S_h [-].
    effective_pressure : float
        p' before dissociation [Pa].
    pore_pressure_rise : float
        Delta u [Pa].
    seed : int
        Pack seed.
    force_tol : float
        Relaxation tolerance [-].
    protocol : {"frictionless", "frictional"}
        Relaxation protocol (frictional: Coulomb coefficient 0.3, a looser frame).
    solid_fraction : float
        Nominal total solid fraction used to size the hydrate share [-] (about 0.57 for frictional packs).
    """
    spec = HydrateSpec(n=n, effective_pressure=effective_pressure, pore_pressure_rise=pore_pressure_rise, seed=seed,
                       force_tol=force_tol, protocol=protocol, solid_fraction=solid_fraction)
    return dissociation_study(tuple(saturations), spec)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description="hydrate dissociation study")
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--saturations", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--protocol", choices=("frictionless", "frictional"), default="frictionless")
    ap.add_argument("--solid-fraction", type=float, default=0.64)
    args = ap.parse_args(argv)
    res = run(args.n, args.saturations, seed=args.seed, protocol=args.protocol, solid_fraction=args.solid_fraction)
    print(format_rows(res))
    print(f"converged: {res.converged}; wall time {res.wall_time:.1f} s (machine shared)")


if __name__ == "__main__":
    main()
