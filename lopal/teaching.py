"""The incremental teaching loop of active data acquisition (Sec. III, Algorithm 2).

Each teaching trial runs the current model with a user in the loop (the robot executes
the learnt motion under shared autonomy, the user corrects it), records the poses and
penalties of what was actually executed, adds that demonstration to the dataset and
refits the model. The loop knows nothing of environments or users: it takes a
``run_trial(model_or_None) -> Demonstration`` callable (a simulated participant in an
env, or a real robot) and a ``fit_fn(demos) -> model`` (e.g.
``lambda demos: lopal.fit(demos, "lp-gmr+i")``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

from lopal.demonstration import Demonstration, DemonstrationError

__all__ = ["TeachingResult", "Trial", "teach"]


@dataclass(frozen=True)
class Trial:
    """One teaching trial.

    Attributes
    ----------
    index : int
        1-based trial number (the initial demonstrations are trial 0).
    demonstration : Demonstration
        What was executed during the trial (poses, penalties, ...).
    model : object
        The model refitted on the dataset *including* this trial.
    n_demos : int
        Size of the dataset the model was fitted on.
    replayed : bool
        True if the trial was taken from ``completed`` (a resumed run), not run.
    rejected : str or None
        Why the trial was left out of the dataset (the learner refused it, e.g. a
        trial in which the robot never moved has zero path length); None if it was
        added. A rejected trial keeps the previous model and ``n_demos``.
    """

    index: int
    demonstration: Demonstration
    model: object
    n_demos: int
    replayed: bool = False
    rejected: str | None = None


@dataclass(frozen=True)
class TeachingResult:
    """Outcome of :func:`teach`.

    Attributes
    ----------
    demos : list of Demonstration
        The final dataset: the initial demonstrations, then one per accepted trial.
    initial_model : object or None
        The model fitted on the initial demonstrations (None without any).
    trials : list of Trial
    """

    demos: list
    initial_model: object
    trials: list

    @property
    def model(self):
        """The final model (after the last trial)."""
        return self.trials[-1].model if self.trials else self.initial_model


def teach(initial_demos: Iterable[Demonstration],
          run_trial: Callable[[object], Demonstration],
          fit_fn: Callable[[list], object], n_trials: int = 3, *,
          completed: Sequence[Demonstration] = (),
          on_trial: Callable[[Trial], None] | None = None) -> TeachingResult:
    """Grow a dataset by ``n_trials`` teaching trials, refitting after each (Algorithm 2).

    Parameters
    ----------
    initial_demos : iterable of Demonstration
        Starting dataset (the paper: one low-performance demonstration, the same for
        every participant). May be empty: the first trial then gets ``model=None``
        (the user demonstrates alone).
    run_trial : callable
        ``run_trial(model_or_None) -> Demonstration``: one trial with the current model.
    fit_fn : callable
        ``fit_fn(demos: list[Demonstration]) -> model``.
    n_trials : int
        Number of teaching trials (the paper: 3).
    completed : sequence of Demonstration
        Trials already run (a resumed run): they are added and refitted in order
        without calling ``run_trial``; ``len(completed) <= n_trials``.
    on_trial : callable, optional
        ``on_trial(trial)`` after every trial's refit: evaluate the new model, write
        results, save the demonstration (so that a killed run can resume).

    Returns
    -------
    TeachingResult

    Raises
    ------
    TypeError
        If ``run_trial`` returns something other than a Demonstration.
    DemonstrationError
        If the initial demonstrations cannot be fitted. A *trial* the learner refuses
        (``fit_fn`` raises DemonstrationError on the grown set, which fitted without
        it, or on the trial alone) is not an error: it is recorded with ``rejected``
        set and the dataset and model stay as they were, as a teacher would discard a
        failed demonstration.
    ValueError
        If ``n_trials`` is negative, ``completed`` is longer than ``n_trials``, or a
        trial's pose dimension differs from the dataset's.
    """
    if int(n_trials) != n_trials or n_trials < 0:
        raise ValueError(f"teach: 'n_trials' must be a non-negative integer, got {n_trials}")
    completed = list(completed)
    if len(completed) > n_trials:
        raise ValueError(f"teach: {len(completed)} completed trials given but "
                         f"n_trials={n_trials}")
    demos = list(initial_demos)
    for i, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise TypeError(f"teach: initial demonstration {i} is a {type(demo).__name__}, "
                            "not a Demonstration")
    _check_dims(demos, "initial demonstrations")
    model = fit_fn(list(demos)) if demos else None
    initial_model = model
    trials = []
    for index in range(1, int(n_trials) + 1):
        replayed = index <= len(completed)
        demo = completed[index - 1] if replayed else run_trial(model)
        if not isinstance(demo, Demonstration):
            raise TypeError(f"teach: trial {index} returned a {type(demo).__name__}, "
                            "not a Demonstration")
        _check_dims(demos + [demo], f"trial {index}")
        rejected = None
        try:
            grown_model = fit_fn(demos + [demo])
        except DemonstrationError as exc:  # the set fitted without it: the trial is at fault
            rejected = str(exc)
        else:
            demos.append(demo)
            model = grown_model
        trial = Trial(index=index, demonstration=demo, model=model, n_demos=len(demos),
                      replayed=replayed, rejected=rejected)
        trials.append(trial)
        if on_trial is not None:
            on_trial(trial)
    return TeachingResult(demos=demos, initial_model=initial_model, trials=trials)


def _check_dims(demos: list, where: str) -> None:
    dims = {demo.poses.shape[1] for demo in demos}
    if len(dims) > 1:
        raise ValueError(f"teach: {where}: demonstrations have different pose dimensions "
                         f"{sorted(dims)}")
