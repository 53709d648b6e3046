"""fem — scikit-fem soil columns: meshes, forms, geostatic Newton solve, modal analysis, time stepping,
arrival picking, meshio export and pyvista rendering.

fem imports emt (never pack or validation). SI units at every boundary.
"""

from fem.laws import ConstantLaw, PoreFluid, PowerLaw, bulk_from_shear
from fem.column import STANDARD_GRAVITY, WATER_DENSITY, Column
from fem.geostatic import GeostaticResult, QuadratureFields, geostatic

__all__ = ["PowerLaw", "ConstantLaw", "PoreFluid", "bulk_from_shear",
           "Column", "STANDARD_GRAVITY", "WATER_DENSITY", "geostatic", "GeostaticResult", "QuadratureFields"]
from fem.modes import ModesResult, dynamic_operators, modes
from fem.waves import CFL_SAFETY, PICK_RULE, Ricker, WaveResult, propagate, stable_time_step, travel_time_integral

__all__ += ["modes", "ModesResult", "dynamic_operators", "Ricker", "propagate", "WaveResult", "PICK_RULE",
            "travel_time_integral", "stable_time_step", "CFL_SAFETY"]
from fem.output import CELL_FIELDS, column_mesh, export_vtu, export_xdmf, render_png, renderer_available

__all__ += ["CELL_FIELDS", "column_mesh", "export_vtu", "export_xdmf", "render_png", "renderer_available"]
from fem import exact
from fem.study import AccuracyRow, AccuracyStudyResult, accuracy_study, hertzian_column

__all__ += ["exact", "accuracy_study", "AccuracyRow", "AccuracyStudyResult", "hertzian_column"]
