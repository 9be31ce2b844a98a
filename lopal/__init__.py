"""LOPAL: local performance-aware active learning from imperfect demonstrations.

Plain functions over numpy arrays (numpy, scipy, scikit-learn only; never gymnasium).
Equation numbers refer to the RA-L 2026 paper.
"""

__version__ = "0.4.0"

from lopal.alignment import align_demonstrations  # noqa: E402
from lopal.autonomy import (  # noqa: E402
    AutonomyFilter,
    c_from_tolerance,
    impedance_gains,
    wrench_autonomy,
)
from lopal.demonstration import (  # noqa: E402
    Demonstration,
    DemonstrationError,
    Reference,
    load_demos,
    save_demos,
)
from lopal.ds import DSPolicy, speed_scale  # noqa: E402
from lopal.gmm import GMM, condition, fit_gmm  # noqa: E402
from lopal.interpolation import interpolate_low_performance  # noqa: E402
from lopal.methods import TrajectoryModel  # noqa: E402  (registers the four methods)
from lopal.performance import local_performance, phase  # noqa: E402
from lopal.presets import PRESETS  # noqa: E402
from lopal.registry import (  # noqa: E402
    UnknownMethodError,
    available_methods,
    fit,
    has_method,
    register_method,
)
from lopal.rotations import e_rot  # noqa: E402
from lopal.shared_autonomy import SharedAutonomyPolicy  # noqa: E402
from lopal.teaching import teach  # noqa: E402

__all__ = [
    "DSPolicy",
    "GMM",
    "PRESETS",
    "TrajectoryModel",
    "align_demonstrations",
    "condition",
    "e_rot",
    "fit_gmm",
    "interpolate_low_performance",
    "local_performance",
    "phase",
    "speed_scale",
    "AutonomyFilter",
    "Demonstration",
    "DemonstrationError",
    "Reference",
    "UnknownMethodError",
    "SharedAutonomyPolicy",
    "available_methods",
    "has_method",
    "c_from_tolerance",
    "fit",
    "impedance_gains",
    "load_demos",
    "register_method",
    "save_demos",
    "teach",
    "wrench_autonomy",
]
