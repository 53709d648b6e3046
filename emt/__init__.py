"""emt — closed-form granular elasticity: grains, contact laws, effective medium theories, tensors,
wave speeds, effective stress, empirical laws and the calibrated :class:`ElasticLaw`.

Only numpy and scipy are imported here. SI units at every boundary.
"""

from emt import contact
from emt.grains import GLASS, HYDRATE, QUARTZ, Grain, Moduli
from emt.law import ElasticLaw, LawResiduals, emt_prefactors
from emt.models import (
    PAIR_FLUCTUATION_MIN_COORDINATION,
    contact_overlap_ratio,
    digby_contact_radius_ratio,
    digby_moduli,
    hertz_mindlin_moduli,
    pair_fluctuation_factors,
    pair_fluctuation_moduli,
    random_pack_contact_stiffness,
    s4_pair_fluctuation_moduli,
    s4_printed_moduli,
    walton_moduli,
)
from emt.tensors import (
    VOIGT_PAIRS,
    ChristoffelResult,
    IsotropicAverageResult,
    WaveSpeeds,
    affine_stiffness,
    christoffel_speeds,
    isotropic_moduli,
    isotropic_stiffness,
    lattice_contacts,
    lattice_stiffness,
    tensor_to_voigt,
    voigt_to_tensor,
    wave_speeds,
)

__all__ = [
    "Grain", "Moduli", "GLASS", "QUARTZ", "HYDRATE", "contact",
    # models
    "contact_overlap_ratio", "random_pack_contact_stiffness", "hertz_mindlin_moduli", "walton_moduli",
    "digby_moduli", "digby_contact_radius_ratio", "pair_fluctuation_factors", "pair_fluctuation_moduli",
    "PAIR_FLUCTUATION_MIN_COORDINATION", "s4_printed_moduli", "s4_pair_fluctuation_moduli",
    # tensors
    "VOIGT_PAIRS", "voigt_to_tensor", "tensor_to_voigt", "isotropic_stiffness", "affine_stiffness",
    "lattice_contacts", "lattice_stiffness", "IsotropicAverageResult", "isotropic_moduli", "WaveSpeeds",
    "wave_speeds", "ChristoffelResult", "christoffel_speeds",
    # law
    "ElasticLaw", "LawResiduals", "emt_prefactors",
]
