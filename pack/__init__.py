"""pack package."""
from pack.frictional import (  # noqa: E402  (engineer B2: frictional protocol)
    FrictionalCompressResult,
    TangentialSprings,
    advance,
    compress_frictional,
    frictional_forces,
)
from pack.cycles import CycleResult, cycle_pressures, load_unload  # noqa: E402  (B2: load-unload cycles)
