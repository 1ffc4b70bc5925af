"""Stage 5, data in and out: the measured profiles (:class:`Profiles`), their file format
(``csv``: CSV + JSON sidecar, parsed and written atomically), the bundled examples; grain-level data
(``grains``: grains and contacts, the generic tables; ``lammps``: LAMMPS dumps; ``mercury``: MercuryDPM's .data
and .fstat; ``pegs``: PeGS2's text output; ``sides``: contacts listed from both grains' sides) coarse-grained into
profiles (``coarse``) and their fabric (``contact_fabric``)."""

from .coarse import COMPONENTS, ContactProfiles, contact_stress, profiles_from_contacts
from .contact_fabric import ContactFabric, contact_fabric
from .examples import example_names, load_example
from .files import atomic_path, atomic_paths, check_destinations, hold_signal, placed, remove_pending
from .grains import Contacts, Grains, Region, incremental, read_contacts, read_grains
from .profiles import Profiles

__all__ = [
    "COMPONENTS",
    "ContactFabric",
    "ContactProfiles",
    "Contacts",
    "Grains",
    "Profiles",
    "Region",
    "atomic_path",
    "atomic_paths",
    "check_destinations",
    "contact_fabric",
    "contact_stress",
    "example_names",
    "hold_signal",
    "incremental",
    "load_example",
    "placed",
    "profiles_from_contacts",
    "read_contacts",
    "read_grains",
    "remove_pending",
]
