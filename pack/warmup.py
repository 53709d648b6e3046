"""Compile every numba kernel of the pack engine once, before the real work (a sweep's worker pool, a report).

numba compiles a kernel at its first call and keeps the machine code in its on-disk cache (``cache=True``, in
the package's ``__pycache__`` or ``NUMBA_CACHE_DIR``). Worker processes started after :func:`warm_up` load the
cached code instead of compiling it again, each for itself and at the same time. A second call in a warm cache
only loads the code (about a second).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["WarmUpResult", "warm_up"]

#: Grains of the tiny packs warm_up relaxes (small: compilation, not relaxation, is the point).
WARM_UP_GRAINS = 48


@dataclass(frozen=True)
class WarmUpResult:
    """What :func:`warm_up` compiled (or loaded from the cache), and how long it took.

    Attributes
    ----------
    wall_time : float
        [s].
    stages : tuple of (str, float)
        Each stage and its wall time [s].
    """

    wall_time: float
    stages: tuple[tuple[str, float], ...]


def warm_up(frictional: bool = True, progress=None) -> WarmUpResult:
    """Compile (or load from numba's cache) the kernels of both relaxation protocols, the neighbour lists and the
    linear response, on tiny packs.

    Parameters
    ----------
    frictional : bool
        Also the frictional protocol's kernels (Mindlin–Coulomb forces, the compiled FIRE loop) and those of
        cemented packs (bond forces, the bonded FIRE loop).
    progress : callable or None
        Called with the name of each stage before it runs (for a progress line).
    """
    import emt
    from pack.compress import SKIN_FRACTION, compress
    from pack.generate import random_pack
    from pack.interactions.bonds import BondSpec, form_bonds
    from pack.minimize import lbfgs as lb
    from pack.neighbours import _binned_counts, _binned_fill, _bin_sort
    from pack.response.moduli import moduli
    from pack.system import HertzSystem

    t0 = time.perf_counter()
    stages = []

    def stage(name, fn):
        if progress is not None:
            progress(name)
        t = time.perf_counter()
        out = fn()
        stages.append((name, time.perf_counter() - t))
        return out

    start = random_pack(n=WARM_UP_GRAINS, seed=1)
    relaxed = stage("frictionless relaxation (L-BFGS, Newton)",
                    lambda: compress(start, grains=emt.GLASS, pressure=1e5, max_iterations=2000).state)

    def block():
        sysm = HertzSystem(relaxed, (emt.GLASS,), np.eye(3) * 1e5, "full", SKIN_FRACTION * 1e-3)
        n, ncell = sysm.radii.shape[0], sysm.basis.shape[0]
        dbar = float(2.0 * np.mean(sysm.radii))
        st = lb.LbfgsState(sysm.evaluate(), n, ncell, 0.5 * np.sqrt(n) * dbar, sysm.p_t * dbar * dbar, sysm)
        st.run_block(sysm, 0, 2, lb.LBFGS_MAX_STEP * float(np.min(sysm.radii)) / dbar, dbar, 1e-8, 0.0)

    stage("compiled L-BFGS block", block)

    def parallel_lists():
        s = np.random.default_rng(0).random((64, 3))
        nb = np.array([3, 3, 3], np.int64)
        begin, members, bx = _bin_sort(s, nb)
        counts = np.empty(64, np.int64)
        cell, radii = np.eye(3) * 1e-2, np.full(64, 1e-3)
        _binned_counts(s, cell, radii, 1e-4, nb, begin, members, bx, counts)
        offsets = np.zeros(64, np.int64)
        np.cumsum(counts[:-1], out=offsets[1:])
        m = int(counts.sum())
        _binned_fill(s, cell, radii, 1e-4, nb, begin, members, bx, offsets, np.empty(m, np.int64),
                     np.empty(m, np.int64), np.empty((m, 3)))

    stage("parallel neighbour lists", parallel_lists)
    stage("linear response", lambda: moduli(relaxed, tangential=True))
    if frictional:
        rough = stage("frictional relaxation (Mindlin-Coulomb, FIRE)",
                      lambda: compress(start, grains=emt.GLASS, pressure=1e5, protocol="frictional", friction=0.5,
                                       max_iterations=200).state)

        def bonded():
            cemented = form_bonds(rough, BondSpec(emt.HYDRATE, 1e5, 1e5), 0.01, friction=0.5)
            compress(cemented, grains=cemented.grains, pressure=2e5, protocol="frictional", friction=0.5,
                     max_iterations=200)

        stage("bonded relaxation (cement bonds, FIRE)", bonded)
    return WarmUpResult(wall_time=time.perf_counter() - t0, stages=tuple(stages))
