"""Configuration of the teaching study (Sec. V): modes, participants, keys, seeds.

Teaching modes (Sec. V-B):

===========  ======================================================================
``gc``       gravity compensation: compliance 0, the user traces the pipe alone. The
             collected data is learnt with ``gc_method`` (LP-GMR+I by default) to
             score the autonomous execution.
``sa-gmr``   shared autonomy (eq. 7-9) executing GMR.
``sa-p-gmr`` shared autonomy executing P-GMR.
``lopal``    shared autonomy executing LP-GMR+I with speed modulation (eq. 6) and the
             red LED (the simulated user corrects when told).
===========  ======================================================================
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

import lopal
from lopal.autonomy import TABLE_I, Arbitration
from lopal_envs.experiments import leaderboard

__all__ = [
    "ARBITRATION_KEYS",
    "ENV_ID",
    "HUMAN",
    "KEY_COLUMNS",
    "SCHEMA",
    "TEACHING_MODES",
    "TeachingConfig",
    "TeachingMode",
    "trial_seed",
]

ENV_ID = "lopal/PipeTrace-v0"
#: The participant who is a person at the pipe env's window (mouse-guided teaching).
HUMAN = "human"
PHYSICS_DT = 1e-3  # Table I's autonomy gains are per step of the 1 kHz loop

KEY_COLUMNS = ("env", "env_kwargs", "demos", "demo_set", "mode", "method", "params",
               "participant", "trial", "seed")
SCHEMA = leaderboard.Schema.for_study("teaching", KEY_COLUMNS)

ARBITRATION_KEYS = ("a", "b", "c", "r_plus", "r_minus", "r_q_minus", "rise_on")


@dataclass(frozen=True)
class TeachingMode:
    """How the robot takes part in a teaching trial.

    Attributes
    ----------
    name : str
    method : str or None
        Registry name of the learner executed under shared autonomy (None: gravity
        compensation, the robot does nothing).
    speed_feedback : bool
        Report eq. 6's speed scale to the user (the LED).
    """

    name: str
    method: str | None
    speed_feedback: bool


TEACHING_MODES = {m.name: m for m in (
    TeachingMode("gc", None, False),
    TeachingMode("sa-gmr", "gmr", False),
    TeachingMode("sa-p-gmr", "p-gmr", False),
    TeachingMode("lopal", "lp-gmr+i", True),
)}


@dataclass(frozen=True)
class TeachingConfig:
    """Everything that determines the results of a teaching run.

    Parameters
    ----------
    env_kwargs : dict
        ``gym.make`` kwargs of ``lopal/PipeTrace-v0`` (e.g. ``{"pipe": 0}``, or
        ``{"n_substeps": 1}`` for the paper's 1 kHz control loop); ``user`` is set per
        participant.
    modes : tuple of str
        Keys of :data:`TEACHING_MODES`.
    participants : tuple of str
        Presets of :data:`lopal_envs.pipe.user.PARTICIPANTS`, or :data:`HUMAN`: a
        person guiding the robot with the mouse in the pipe env's window (in this
        process, one trial after another).
    trials : int
        Teaching trials per unit (the paper: 3).
    seed : int
        Base seed of every episode (:func:`trial_seed`), >= 0.
    gc_method : str
        Learner for the data collected in gravity compensation.
    method_params : dict
        ``{method: {param: value}}`` for ``lopal.fit``.
    arbitration : dict
        Overrides of eq. 7-9's parameters (keys ``a b c r_plus r_minus r_q_minus
        rise_on``); Table I by default.
    max_steps : int or None
        Cut episodes shorter than the env's limit (tests, quick looks).
    stall_time : float or None
        End an episode (truncated) once ``info["progress"]`` has not grown for this
        many seconds (a DS at the end of a reference that stops short of the pipe's
        end); None: only the env's own limit.
    """

    env_kwargs: dict = field(default_factory=dict)
    modes: tuple = tuple(TEACHING_MODES)
    participants: tuple = ("P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8")
    trials: int = 3
    seed: int = 0
    gc_method: str = "lp-gmr+i"
    method_params: dict = field(default_factory=dict)
    arbitration: dict = field(default_factory=dict)
    max_steps: int | None = None
    stall_time: float | None = 2.0

    def __post_init__(self):
        import lopal
        from lopal_envs.pipe.user import PARTICIPANTS

        unknown = [m for m in self.modes if m not in TEACHING_MODES]
        if unknown or not self.modes:
            raise ValueError(f"unknown teaching mode(s) {unknown}; known: "
                             f"{', '.join(TEACHING_MODES)}")
        unknown = [p for p in self.participants if p not in PARTICIPANTS and p != HUMAN]
        if unknown or not self.participants:
            raise ValueError(f"unknown participant(s) {unknown}; known: "
                             f"{', '.join(PARTICIPANTS)}, {HUMAN}")
        if int(self.trials) != self.trials or self.trials < 1:
            raise ValueError(f"trials must be a positive integer, got {self.trials}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed}")
        if self.max_steps is not None and (int(self.max_steps) != self.max_steps
                                           or self.max_steps < 1):
            raise ValueError(f"max_steps must be a positive integer, got {self.max_steps}")
        bad = [k for k in self.arbitration if k not in ARBITRATION_KEYS]
        if bad:
            raise ValueError(f"unknown arbitration parameter(s) {bad}; known: "
                             f"{', '.join(ARBITRATION_KEYS)}")
        Arbitration(**self.arbitration_params())  # eq. 7-9's own checks name the value
        if self.stall_time is not None and not (np.isfinite(self.stall_time)
                                                and self.stall_time > 0):
            raise ValueError(f"stall_time must be positive or None, got {self.stall_time}")
        if "user" in self.env_kwargs:
            raise ValueError("env_kwargs must not set 'user': it is set per participant")
        if not lopal.has_method(self.gc_method):
            raise ValueError(f"unknown gc_method '{self.gc_method}'; available: "
                             f"{', '.join(lopal.available_methods())}")

    def learner(self, mode: str) -> str:
        return TEACHING_MODES[mode].method or self.gc_method

    def arbitration_params(self) -> dict:
        params = {k: TABLE_I[k] for k in ("a", "b", "c", "r_plus", "r_minus", "r_q_minus")}
        params["rise_on"] = "wrench"
        params.update(self.arbitration)
        return params

    def key(self, mode: str, participant: str, trial: int, demos: str,
            demo_set: str) -> dict:
        """The key columns of one leaderboard row (``demos``, ``demo_set``: the initial
        demonstration's label and content hash)."""
        method = self.learner(mode)
        # the version: a release that changes a default computes its own rows
        params = {"fit": self.method_params.get(method, {}),
                  "arbitration": self.arbitration_params(), "max_steps": self.max_steps,
                  "stall_time": self.stall_time, "lopal": lopal.__version__}
        return {
            "env": ENV_ID, "env_kwargs": leaderboard.format_value(dict(self.env_kwargs)),
            "demos": demos, "demo_set": demo_set, "mode": mode, "method": method,
            "params": leaderboard.format_value(params), "participant": participant,
            "trial": trial, "seed": self.seed,
        }


def trial_seed(seed: int, participant: str, trial: int, autonomous: bool = False) -> int:
    """Env reset seed of one episode: the same in every mode (paired comparisons)."""
    name = int.from_bytes(hashlib.sha256(participant.encode()).digest()[:4], "little")
    words = [int(seed), name, int(trial), int(autonomous)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])
