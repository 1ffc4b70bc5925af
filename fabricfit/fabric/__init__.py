"""Stage 1, the fabric: the moments (:class:`Fabric`), the stiffness M they build, whether a
density can have them (admissibility, stability), and the families a fit works in."""

from .admissible import (
    admissibility_margin,
    check_fabric,
    from_unconstrained,
    is_admissible,
    is_stable,
    orthotropic_rho2_range,
    stability_margin,
    to_unconstrained,
    toeplitz,
)
from .core import FIELDS, Fabric, axis_asymmetry, rotate
from .families import FAMILIES, Family, GeneralFamily, OrthotropicFamily, family
from .stiffness import compliance, fabric_tensors, reorientation, stiffness, strain_from_stress, stress_from_strain

__all__ = [
    "FAMILIES",
    "FIELDS",
    "Fabric",
    "axis_asymmetry",
    "Family",
    "GeneralFamily",
    "OrthotropicFamily",
    "admissibility_margin",
    "check_fabric",
    "compliance",
    "fabric_tensors",
    "family",
    "from_unconstrained",
    "is_admissible",
    "is_stable",
    "orthotropic_rho2_range",
    "reorientation",
    "rotate",
    "stability_margin",
    "stiffness",
    "strain_from_stress",
    "stress_from_strain",
    "to_unconstrained",
    "toeplitz",
]
