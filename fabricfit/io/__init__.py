"""Stage 5, data in and out: the measured profiles (:class:`Profiles`), their file format
(``csv``: CSV + JSON sidecar, parsed and written atomically), the bundled examples."""

from .examples import example_names, load_example
from .files import atomic_path, atomic_paths, check_destinations, hold_signal, placed, remove_pending
from .profiles import Profiles

__all__ = [
    "Profiles",
    "atomic_path",
    "atomic_paths",
    "check_destinations",
    "example_names",
    "hold_signal",
    "load_example",
    "placed",
    "remove_pending",
]
