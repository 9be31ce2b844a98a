"""LOPAL: local performance-aware active learning from imperfect demonstrations.

Plain functions over numpy arrays (numpy, scipy, scikit-learn only; never gymnasium).
Equation numbers refer to the RA-L 2026 paper.
"""

__version__ = "0.1.0"

from lopal.demonstration import (  # noqa: E402
    Demonstration,
    DemonstrationError,
    Reference,
    load_demos,
    save_demos,
)
from lopal.registry import (  # noqa: E402
    UnknownMethodError,
    available_methods,
    fit,
    register_method,
)

__all__ = [
    "Demonstration",
    "DemonstrationError",
    "Reference",
    "UnknownMethodError",
    "available_methods",
    "fit",
    "load_demos",
    "register_method",
    "save_demos",
]
