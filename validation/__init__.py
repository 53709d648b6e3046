"""validation — scenes, the pipeline ``run(scene) -> Results``, sweeps (local process pool or Dask), the
cache, the report and the ``emtcal`` command line.

>>> from validation import load_scene, resolve_effects
>>> resolve_effects(load_scene("quick")).pack.dof_per_grain
6
"""

from validation.pipeline import Results, run
from validation.scenes import Scene, SceneError, load_scene, parse_scene, resolve_effects

__all__ = ["run", "Results", "Scene", "SceneError", "load_scene", "parse_scene", "resolve_effects"]
