"""The teaching study of Sec. V: ``config`` (modes, keys, seeds), ``run`` (units on the
runner), ``analysis`` (statistics, the paper's claims, plots)."""

from lopal_envs.experiments.teaching.config import (
    TEACHING_MODES,
    TeachingConfig,
    TeachingMode,
    trial_seed,
)
from lopal_envs.experiments.teaching.run import TeachingStudy, initial_demonstration, run_teaching

__all__ = ["TEACHING_MODES", "TeachingConfig", "TeachingMode", "TeachingStudy",
           "initial_demonstration", "run_teaching", "trial_seed"]
