"""pack — grain scale: periodic (sheared) cells, generation, neighbour lists, Hertz forces/energy/Hessian,
relaxation to a target pressure, contact network statistics.

Public entry points (DESIGN.md): :func:`random_pack`, :func:`lattice`, :func:`compress`,
:func:`contact_network`. SI units at every boundary.
"""

from pack.state import Contacts, PackState, contact_stiffness, find_contacts, pair_constants
from pack.generate import lattice, random_pack
from pack.relax import CompressResult, FireSpec, compress
from pack.network import ContactNetwork, contact_network

__all__ = [
    "PackState", "Contacts", "find_contacts", "pair_constants", "contact_stiffness",
    "random_pack", "lattice", "compress", "CompressResult", "FireSpec", "contact_network", "ContactNetwork",
]
from pack.frictional import (  # noqa: E402  (engineer B2: frictional protocol)
    FrictionalCompressResult,
    TangentialSprings,
    advance,
    compress_frictional,
    frictional_forces,
)
from pack.cycles import CycleResult, cycle_pressures, load_unload  # noqa: E402  (B2: load-unload cycles)
from pack.moduli import (  # noqa: E402  (engineer D: elastic moduli of relaxed packs)
    ModuliResult,
    PressureScalingResult,
    SweepResult,
    fixed_network_scaling,
    moduli,
    strain_sweep,
)
from pack.waves import (  # noqa: E402  (engineer D: DEM wave tests in lattices)
    DisorderStudyResult,
    WaveTestResult,
    prestressed_lattice,
    wave_disorder_study,
    wave_test,
)
from pack.moduli import (  # noqa: E402  (engineer D: theory comparison, accuracy study, p-scaling)
    AccuracyStudyResult,
    TheoryComparisonResult,
    compare_with_theory,
    moduli_accuracy_study,
    reprepared_scaling,
)
