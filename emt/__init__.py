"""emt — closed-form granular elasticity: grains, contact laws, effective medium theories, tensors,
wave speeds, effective stress, empirical laws and the calibrated :class:`ElasticLaw`.

Only numpy and scipy are imported here. SI units at every boundary.
"""

from emt.grains import GLASS, HYDRATE, QUARTZ, Grain, Moduli
from emt import contact

__all__ = ["Grain", "Moduli", "GLASS", "QUARTZ", "HYDRATE", "contact"]
