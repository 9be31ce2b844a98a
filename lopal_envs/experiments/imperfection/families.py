"""Families of imperfect demonstrations that the toolkit's scripted driver does not make.

Every family is a seeded generator of geometric demonstrations along the centreline of a
held-out track or pipe (:data:`FAMILIES`; ``docs/imperfection.md``): a demonstration is
a path ``s(t)`` along the centreline (a speed profile sampled at the env's ``dt``) and an
offset from it (the car: lateral, metres; the pipe: the tip's gap above the pipe's top
and a sideways slip), with the imperfections of its family (excursions, a stretch every
demo fails, pauses, drift, jitter, demonstrators of differing skill). The penalties are
the env's own (``pose_penalties``), never computed here. Nothing here drives the env:
the envs are asked for their geometry (``track.point_at``, ``pipe.at``) and penalties.

``generate(family, seed, n_demos)`` gives the same demonstrations for the same seed
(``numpy.random.default_rng([FAMILY_STREAM, family index, seed, demo])``), other ones
for another seed; demo ``i`` does not depend on ``n_demos``. ``export_family_minari``
writes a set as a Minari dataset (poses as observations, their finite differences as
actions: ``docs/datasets.md``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

__all__ = ["CAR_ENV", "FAMILIES", "Family", "PIPE_ENV", "export_family_minari", "family_env",
           "generate"]

MODULE = "lopal_envs.experiments.imperfection.families"
CAR_ENV = "lopal/CarTrack-v0"
PIPE_ENV = "lopal/PipeTrace-v0"
FAMILY_STREAM = 0x1F4B  # the seed word of every family's generator

# Held-out geometry: none of the defaults was tuned on these (the ablation study used
# the default track 7 and tracks 101-106, the pipe studies pipe 0).
CAR_TRACKS = {"track": 211, "track_width": 9.0}, {"track": 212, "track_width": 10.0}, \
    {"track": 213, "track_width": 11.0}
PIPES = {"pipe": 21}, {"pipe": 22}, {"pipe": 23}


@dataclass(frozen=True)
class Family:
    """One family of imperfect demonstrations.

    Attributes
    ----------
    name : str
    env_id : str
    env_kwargs : dict
        The held-out track or pipe (``gym.make`` kwargs).
    description : str
        One line, for the docs.
    demo : callable
        ``demo(geometry, rng, index, set_rng) -> dict`` of :func:`_car_lap` /
        :func:`_pipe_pass` arguments for demo ``index`` (its ``"tier"``: the
        demonstrator's quality tier); ``set_rng`` draws what the set shares (the places
        where its demos get into trouble).
    """

    name: str
    env_id: str
    env_kwargs: dict
    description: str
    demo: Callable


# ------------------------------------------------------------------ the car
CAR_DT = 0.02  # the car env's control period (s)


def _window(s, start, length, ramp):
    """Raised-cosine plateau over ``[start, start + length]`` (ramps of ``ramp``), (M,)."""
    u = np.clip(np.minimum(s - start, start + length - s) / ramp, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def _smooth_line(rng, s, period, amplitude, n_waves=4):
    """A smooth random curve over ``s``: a few sines of wavelengths ``period / k``."""
    out = np.zeros_like(s)
    for k in rng.integers(2, 9, size=n_waves):
        out += np.sin(2 * np.pi * k * s / period + rng.uniform(0, 2 * np.pi))
    return amplitude * out / n_waves


def _speeds(rng, n_steps_hint, s_total, dt, mean_speed, variation, pauses):
    """Arc length at every step: a speed varying by ``variation`` (fraction) along the
    way, with ``pauses`` ``(position fraction, seconds)`` standing still."""
    grid = np.linspace(0.0, s_total, 512)
    speed = mean_speed * (1.0 + _smooth_line(rng, grid, s_total, variation))
    speed = np.maximum(speed, 0.2 * mean_speed)
    s, out, paused = 0.0, [], set()
    while s < s_total:
        out.append(s)
        for i, (where, seconds) in enumerate(pauses):
            if i not in paused and s >= where * s_total:
                paused.add(i)
                out.extend([s] * int(round(seconds / dt)))
        s += float(np.interp(s, grid, speed)) * dt
        if len(out) > 20 * n_steps_hint:  # a guard: speeds are bounded away from 0
            raise RuntimeError("speed profile does not advance")
    out.append(s_total)
    return np.asarray(out)


def _car_lap(track, rng, *, tier, speed=15.0, variation=0.2, line=0.3, excursions=(),
             pauses=(), drift=None, jitter=0.0):
    """Poses ``(N, 2)`` of one lap.

    ``line``: the racing line's amplitude (fraction of the half width); ``excursions``:
    ``(start fraction, length m, side +1 left / -1 right, depth m beyond the edge)``;
    ``drift``: ``(start fraction, length fraction, side, depth)``, a slow drift off the
    road and back; ``jitter``: the std (m) of a step-to-step lateral shake (smoothed
    over 3 samples).
    """
    length, half = track.length, track.half_width
    s = _speeds(rng, int(length / speed / CAR_DT), length, CAR_DT, speed, variation, pauses)
    offset = _smooth_line(rng, s, length, line * half)
    for start, ex_length, side, depth in excursions:
        w = _window(s, start * length, ex_length, min(0.3 * ex_length, 8.0))
        offset = (1 - w) * offset + w * side * (half + depth)
    if drift is not None:
        start, span, side, depth = drift
        w = _window(s, start * length, span * length, 0.4 * span * length)
        offset = (1 - w) * offset + w * side * (half + depth)
    if jitter:
        shake = np.convolve(rng.normal(0.0, jitter, len(s)), np.ones(3) / 3, mode="same")
        offset = offset + shake
    ahead, behind = track.point_at(s + 0.5), track.point_at(s - 0.5)
    tangent = (ahead - behind) / np.linalg.norm(ahead - behind, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    return track.point_at(s) + offset[:, None] * normal


def _car_excursions(rng, count, length_range, sides, depth=(1.0, 4.0), region=(0.08, 0.92)):
    """``count`` excursions at separate random places of the lap."""
    slots = np.sort(rng.choice(np.arange(12), size=count, replace=False))
    span = (region[1] - region[0]) / 12
    return tuple((region[0] + (k + rng.uniform(0.1, 0.5)) * span,
                  float(rng.uniform(*length_range)), side, float(rng.uniform(*depth)))
                 for k, side in zip(slots, sides, strict=True))


def _failed(rng, regions, p_fail, depth=(1.0, 4.0)):
    """The set's trouble ``regions`` this demo fails, each with probability ``p_fail``
    (start and length jittered by the demo, a depth of its own)."""
    return tuple((start + rng.uniform(-0.004, 0.004), length * rng.uniform(0.8, 1.2), side,
                  float(rng.uniform(*depth)))
                 for (start, length, side, _), fail in
                 zip(regions, rng.uniform(size=len(regions)) < p_fail, strict=True) if fail)


# A family's demo function: (geometry, rng of the demo, index, rng of the set) -> spec.
# The set's rng is fresh for every demo and seeded alike: the places where demos of one
# set get into trouble are the set's (hard bends are hard for everyone), what each demo
# does there its own.
def _one_side(track, rng, index, set_rng):
    regions = _car_excursions(set_rng, 3, (12, 25), (1, 1, 1))
    return {"tier": "imperfect", "excursions": _failed(rng, regions, 2 / 3)}


def _alternating_long(track, rng, index, set_rng):
    regions = _car_excursions(set_rng, 2, (40, 80), (1, -1))
    return {"tier": "imperfect", "excursions": _failed(rng, regions, 2 / 3)}


def _shared_stretch(track, rng, index, set_rng):
    shared, other = _car_excursions(set_rng, 2, (25, 40), (1, -1))
    return {"tier": "imperfect", "excursions": _failed(rng, (shared,), 1.0, (1.5, 4.0))
            + _failed(rng, (other,), 0.5)}


def _pauses_uneven(track, rng, index, set_rng):
    regions = _car_excursions(set_rng, 2, (10, 30),
                              tuple(int(v) for v in set_rng.choice([-1, 1], 2)))
    pauses = tuple((float(rng.uniform(0.1, 0.9)), float(rng.uniform(1.0, 3.0)))
                   for _ in range(2))
    return {"tier": "imperfect", "variation": 0.6, "pauses": pauses,
            "excursions": _failed(rng, regions, 2 / 3)}


def _drift(track, rng, index, set_rng):
    start, span, side = set_rng.uniform(0.15, 0.6), set_rng.uniform(0.1, 0.25), \
        int(set_rng.choice([-1, 1]))
    if rng.uniform() < 1 / 3:  # this demo holds its line
        return {"tier": "imperfect"}
    return {"tier": "imperfect", "drift": (float(start + rng.uniform(-0.02, 0.02)),
                                           float(span * rng.uniform(0.8, 1.2)), side,
                                           float(rng.uniform(1.0, 3.0)))}


def _jitter(track, rng, index, set_rng):
    return {"tier": "imperfect", "line": 0.9, "jitter": 0.5 * track.half_width}


SKILLS = {  # tier: (line, jitter / half width, probability of failing a region, speed,
    # speed variation)
    "expert": (0.2, 0.0, 0.1, 17.0, 0.1),
    "average": (0.35, 0.05, 0.5, 14.0, 0.25),
    "novice": (0.5, 0.15, 0.9, 11.0, 0.4),
}


def _skill(track, rng, index, set_rng):
    regions = _car_excursions(set_rng, 3, (10, 50),
                              tuple(int(v) for v in set_rng.choice([-1, 1], 3)))
    tier = ("novice", "average", "expert")[int(rng.choice(3, p=(0.4, 0.4, 0.2)))]
    line, jitter, p_fail, speed, variation = SKILLS[tier]
    return {"tier": tier, "line": line, "jitter": jitter * track.half_width,
            "speed": speed, "variation": variation,
            "excursions": _failed(rng, regions, p_fail)}


def _mix(track, rng, index, set_rng):
    pick = (_one_side, _alternating_long, _pauses_uneven, _drift, _jitter)
    return pick[int(rng.integers(len(pick)))](track, rng, index, set_rng)


# ------------------------------------------------------------------ the pipe
PIPE_DT = 0.01  # the pipe env's control period at its default 10 substeps (s)


def _pipe_pass(pipe, rng, *, tier, speed=0.045, variation=0.2, lifts=(), slips=(),
               pauses=(), press=0.0005, jitter=0.0, wobble=0.03):
    """Poses ``(N, 6)`` of one pass along the pipe's top.

    The tip sphere's centre rides ``radius - press`` above the pipe axis along the
    top normal; ``lifts``: ``(start fraction, length m, height m)`` lift-offs;
    ``slips``: ``(start fraction, length m, sideways m)``; ``jitter``: std (m) of the
    gap's step-to-step shake (smoothed over 5 samples); ``wobble``: amplitude (rad) of a
    slow orientation wobble about the env's reference orientation (rotation vector 0).
    """
    from lopal_envs.pipe.task import PIPE_RADIUS, TIP_RADIUS

    length = pipe.length
    s = _speeds(rng, int(length / speed / PIPE_DT), length, PIPE_DT, speed, variation, pauses)
    gap = np.full_like(s, -press)
    side = np.zeros_like(s)
    for start, ex_length, height in lifts:
        gap += height * _window(s, start * length, ex_length, 0.3 * ex_length)
    for start, ex_length, sideways in slips:
        side += sideways * _window(s, start * length, ex_length, 0.3 * ex_length)
    if jitter:
        gap += np.convolve(rng.normal(0.0, jitter, len(s)), np.ones(5) / 5, mode="same")
    top = pipe.top_normal(s)
    lateral = np.cross(pipe.tangent(s), top)
    position = (pipe.at(s) + (PIPE_RADIUS + TIP_RADIUS + gap)[:, None] * top
                + side[:, None] * lateral)
    rotation = np.stack([_smooth_line(rng, s, length, wobble) for _ in range(3)], axis=1)
    return np.concatenate([position, rotation], axis=1)


def _pipe_events(rng, count, length_range, size_range, region=(0.08, 0.92)):
    slots = np.sort(rng.choice(np.arange(8), size=count, replace=False))
    span = (region[1] - region[0]) / 8
    return tuple((region[0] + (k + rng.uniform(0.1, 0.5)) * span,
                  float(rng.uniform(*length_range)), float(rng.uniform(*size_range)))
                 for k in slots)


def _pipe_failed(rng, regions, p_fail, size_range):
    return tuple((start + rng.uniform(-0.005, 0.005), length * rng.uniform(0.8, 1.2),
                  float(rng.uniform(*size_range)))
                 for (start, length, _), fail in
                 zip(regions, rng.uniform(size=len(regions)) < p_fail, strict=True) if fail)


def _lift_offs(pipe, rng, index, set_rng):
    regions = _pipe_events(set_rng, 3, (0.02, 0.06), (0.0, 0.0))
    return {"tier": "imperfect", "lifts": _pipe_failed(rng, regions, 2 / 3, (0.004, 0.015))}


def _pipe_shared(pipe, rng, index, set_rng):
    shared, other = _pipe_events(set_rng, 2, (0.04, 0.07), (0.0, 0.0))
    return {"tier": "imperfect", "lifts": _pipe_failed(rng, (shared,), 1.0, (0.005, 0.015)),
            "slips": _pipe_failed(rng, (other,), 0.5, (0.006, 0.012))}


def _pipe_jitter_pauses(pipe, rng, index, set_rng):
    pauses = tuple((float(rng.uniform(0.1, 0.9)), float(rng.uniform(0.5, 1.5)))
                   for _ in range(2))
    return {"tier": "imperfect", "variation": 0.5, "pauses": pauses, "jitter": 0.003}


def _pipe_skill(pipe, rng, index, set_rng):
    regions = _pipe_events(set_rng, 3, (0.02, 0.08), (0.0, 0.0))
    tier = ("novice", "average", "expert")[int(rng.choice(3, p=(0.4, 0.4, 0.2)))]
    jitter, p_fail = {"expert": (0.0, 0.1), "average": (0.001, 0.5),
                      "novice": (0.002, 0.9)}[tier]
    return {"tier": tier, "jitter": jitter,
            "lifts": _pipe_failed(rng, regions, p_fail, (0.004, 0.02))}


def _families() -> dict:
    car = [
        ("car-one-side", _one_side, "three trouble spots a set, each left of the road "
         "by 1-4 m over 12-25 m in 2 of 3 demos"),
        ("car-alternating-long", _alternating_long, "two long trouble stretches (40-80 m), "
         "one each side, each failed by 2 of 3 demos"),
        ("car-shared-stretch", _shared_stretch, "one stretch (25-40 m) every demo "
         "leaves the road in, another half of them"),
        ("car-pauses-uneven", _pauses_uneven, "two pauses (1-3 s standing still), "
         "speed varying by 60 % (uneven sampling along the path), two trouble spots (2/3)"),
        ("car-drift", _drift, "a slow drift off the road (1-3 m) and "
         "back over 10-25 % of the lap, at the set's place, in 2 of 3 demos"),
        ("car-jitter", _jitter, "a wide line with a lateral shake of 0.5 half-widths: "
         "many short penalised stretches"),
        ("car-skill", _skill, "demonstrators of differing skill: novice "
         "(40 %), average (40 %), expert (20 %): line, shake, speed and how often each "
         "fails the set's three trouble spots (0.9 / 0.5 / 0.1)"),
        ("car-mix", _mix, "each demo from one of one-side, alternating-long, "
         "pauses-uneven, drift, jitter"),
    ]
    pipe = [
        ("pipe-lift-offs", _lift_offs, "three trouble spots a set, each a lift-off "
         "(2-6 cm long, 4-15 mm high) in 2 of 3 demos"),
        ("pipe-shared-stretch", _pipe_shared, "one stretch every demo lifts off in, "
         "another where half of them slip sideways (6-12 mm)"),
        ("pipe-jitter-pauses", _pipe_jitter_pauses, "a gap shaking by 3 mm, two pauses "
         "(0.5-1.5 s), speed varying by 50 %"),
        ("pipe-skill", _pipe_skill, "demonstrators of differing skill: shake "
         "and how often each lifts off at the set's three spots, by tier"),
    ]
    out = {}
    for i, (name, fn, text) in enumerate(car):
        out[name] = Family(name, CAR_ENV, CAR_TRACKS[i % len(CAR_TRACKS)], text, fn)
    for i, (name, fn, text) in enumerate(pipe):
        out[name] = Family(name, PIPE_ENV, PIPES[i % len(PIPES)], text, fn)
    return out


#: Every family by name (car families first).
FAMILIES: dict[str, Family] = _families()


def family_env(family: str):
    """The family's env (``gym.make(env_id, **env_kwargs)``, unwrapped)."""
    import gymnasium as gym

    import lopal_envs  # noqa: F401  (registers the env ids)

    f = FAMILIES[family]
    return gym.make(f.env_id, **f.env_kwargs).unwrapped


def generate(family: str, seed: int, n_demos: int = 5, env=None) -> list:
    """``n_demos`` demonstrations of ``family`` drawn with ``seed``.

    Parameters
    ----------
    family : str
        A key of :data:`FAMILIES`.
    seed : int
        >= 0.
    n_demos : int
    env : gymnasium.Env, optional
        The family's env (:func:`family_env`), reused when given.

    Returns
    -------
    list of lopal.Demonstration
        ``poses`` (car (N, 2), pipe (N, 6)), ``penalties`` from the env's
        ``pose_penalties``, ``dt``, ``env_id``; ``meta`` holds the family, seed, index,
        quality ``tier``, ``env_kwargs`` and ``spec`` (the demo's generator arguments:
        excursions, pauses, speed, ...). No observations or actions: nothing was driven.
    """
    from lopal import Demonstration

    if family not in FAMILIES:
        raise KeyError(f"unknown family {family!r}; families: {', '.join(FAMILIES)}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    f = FAMILIES[family]
    own = env is None
    env = family_env(family) if own else env.unwrapped
    car = f.env_id == CAR_ENV
    geometry = env.track if car else env.pipe
    index = list(FAMILIES).index(family)
    demos = []
    try:
        for i in range(n_demos):
            rng = np.random.default_rng([FAMILY_STREAM, index, int(seed), i])
            set_rng = np.random.default_rng([FAMILY_STREAM, index, int(seed)])
            spec = f.demo(geometry, rng, i, set_rng)
            poses = (_car_lap if car else _pipe_pass)(geometry, rng, **spec)
            demos.append(Demonstration(
                poses=poses, penalties=np.asarray(env.pose_penalties(poses), dtype=float),
                dt=CAR_DT if car else PIPE_DT, env_id=f.env_id,
                meta={"family": family, "seed": int(seed), "index": i, "tier": spec["tier"],
                      "env_kwargs": dict(f.env_kwargs), "generator": MODULE,
                      "spec": {k: v for k, v in spec.items() if k != "tier"}}))
    finally:
        if own:
            env.close()
    return demos


def export_family_minari(family: str, seed: int, dataset_id: str, n_demos: int = 5, *,
                         datasets_root=None, overwrite: bool = False):
    """Write a family's demo set (:func:`generate`) as a Minari dataset.

    :func:`lopal_envs.datasets.export_pose_minari`: observations are the poses, actions
    their finite differences over ``dt``, rewards ``-penalty``; ``infos`` hold the
    penalty and the env's ``pose_quality`` of each pose (its continuous quality, from
    the same geometry as the penalty). The dataset's metadata: ``lopal_family``,
    ``lopal_seed``, ``lopal_generator`` (module, seed words, ``n_demos``, each demo's
    generator arguments), ``lopal_tiers`` (per episode), ``lopal_env_id`` and
    ``lopal_env_kwargs`` (the held-out track or pipe; also the dataset's eval env),
    ``lopal_version``, ``lopal_actions``.

    Parameters
    ----------
    family : str
        A key of :data:`FAMILIES`.
    seed : int
    dataset_id : str
        Minari id, e.g. ``"lopal/car-skill-s0-v0"``.
    n_demos : int
    datasets_root, overwrite : see :func:`lopal_envs.datasets.export_minari`

    Returns
    -------
    minari.MinariDataset
    """
    import lopal
    from lopal_envs.datasets import export_pose_minari

    if family not in FAMILIES:
        raise KeyError(f"unknown family {family!r}; families: {', '.join(FAMILIES)}")
    f = FAMILIES[family]
    env = family_env(family)
    try:
        demos = [replace(d, quality=np.asarray(env.pose_quality(d.poses), dtype=float))
                 for d in generate(family, seed, n_demos, env)]
        eval_env = env.spec
    finally:
        env.close()
    tiers = [d.meta["tier"] for d in demos]
    description = (
        f"{n_demos} demonstrations of the LOPAL imperfection family {family} (seed {seed}): "
        f"{f.description}. Generated geometrically along the centreline of {f.env_id} "
        f"{json.dumps(f.env_kwargs)}, never driven in the env: observations are the poses, "
        "actions their finite differences over dt, rewards minus the env's pose penalty; "
        "the env is the eval env only (its observations are not these).")
    metadata = {
        "lopal_family": family, "lopal_seed": int(seed), "lopal_tiers": tiers,
        "lopal_generator": {"module": MODULE, "seed_words": [
            FAMILY_STREAM, list(FAMILIES).index(family), int(seed)], "n_demos": n_demos,
            "demos": [d.meta["spec"] for d in demos]},
        "lopal_env_id": f.env_id, "lopal_env_kwargs": dict(f.env_kwargs),
        "lopal_version": lopal.__version__}
    return export_pose_minari(demos, dataset_id, description=description,
                              dataset_metadata=metadata, eval_env=eval_env,
                              datasets_root=datasets_root, overwrite=overwrite,
                              code_permalink=f"{MODULE}.export_family_minari")
