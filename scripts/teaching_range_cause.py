"""Why the pipe's teaching study collapses with ``normalize="range"``: the figures.

LP-GMR+I is fitted on the teaching study's initial demonstration (trial 0, the same for
every participant) with each (``normalize``, ``eq3``) of
``docs/results/imperfection/teaching_check.csv``, and its model is executed
autonomously as the study does (full stiffness, 2 s stall cut), with the arm's joint
friction and without it. Per configuration it prints the autonomous performance and
progress, the reference's penalised fraction, where the episode stopped (the DS index
``j``; there the reference's path speed, eq. 6's ``s``, the feed-forward ``s |v_ref|``,
the rotation's share of the 6-D distance per reference step and the reference's gap
above the pipe), the eq. 4 stretch ``m-..m+`` around ``j`` (the arc length along the
pipe of eq. 3's pose at ``m-`` against the demo's at that phase, and the chord's
speed), and the component eq. 3 picks at ``m-`` (its mean phase and ``l`` std, beside
the four components nearest in phase).
``docs/imperfection.md`` quotes them (about a minute on one core).

    python scripts/teaching_range_cause.py
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.stats import multivariate_normal

import lopal
from lopal.ds import speed_scale
from lopal.performance import phase
from lopal_envs.experiments.metrics import traced_without_penalty
from lopal_envs.experiments.teaching import TeachingConfig, initial_demonstration, trial_seed
from lopal_envs.experiments.teaching.run import make_env
from lopal_envs.rollout import rollout, twist_controller

#: The configurations of the teaching check.
CONFIGS = (("all", "widen"), ("all", "clip"), ("all-but-l", "clip"), ("range", "clip"))


def autonomous_episode(model, env_kwargs: dict) -> tuple[float, float, int]:
    """The study's autonomous execution of ``model`` (trial 0's seed).

    Returns
    -------
    performance : float
        Percentage of the pipe traced without penalty.
    progress : float
        ``info["progress"]`` at the end, in [0, 1].
    index : int
        The DS's last nearest reference sample ``j``.
    """
    config = TeachingConfig(env_kwargs=env_kwargs)
    env = make_env(config)
    policy = model.policy()
    progress = []
    try:
        demo = rollout(env, twist_controller(env, policy),
                       seed=trial_seed(config.seed, "autonomous", 0, autonomous=True),
                       on_reset=lambda obs, info: progress.append(info["progress"]),
                       on_step=lambda *step: progress.append(step[-1]["progress"]))
    finally:
        env.close()
    return traced_without_penalty(np.array(progress), demo.penalties), progress[-1], policy.index


def step_figures(model, reference, pipe, j: int) -> dict:
    """At reference sample ``j``: path speed (mm/s), eq. 6's ``s`` (Table I's delta and
    s_min), the feed-forward ``s |v_ref|`` (mm/s), the rotation's share
    ``rotation_length |w| / |v|`` of the 6-D distance per step and the reference's gap
    above the pipe (mm, negative inside it)."""
    twist = reference.twist[j]
    speed, turn = np.linalg.norm(twist[:3]), np.linalg.norm(twist[3:])
    scale = speed_scale(reference.performance, j)
    return {"v": 1e3 * speed, "s": scale, "ff": 1e3 * scale * speed,
            "rot": model.rotation_length * turn / speed,
            "gap": 1e3 * float(pipe.gap(reference.poses[j:j + 1, :3])[0])}


def interpolation_stretch(l_ref: np.ndarray, j: int, l_th: float) -> tuple[int, int] | None:
    """The eq. 4 stretch around ``j``: the last sample with ``l_ref >= l_th`` before it
    and the first after it; None where ``j`` is not interpolated."""
    good = np.clip(l_ref, 0.0, 1.0) >= l_th
    if good[j] or not good[:j].any() or not good[j:].any():
        return None
    return int(np.flatnonzero(good[:j])[-1]), int(j + np.flatnonzero(good[j:])[0])


def responsibilities(gmm, point) -> np.ndarray:
    """Eq. 3's responsibilities ``h_k`` of ``point = [phase, l]``, shape (K,)."""
    density = np.array([w * multivariate_normal.pdf(point, mean[:2], cov[:2, :2])
                        for w, mean, cov in zip(gmm.weights, gmm.means, gmm.covariances,
                                                strict=True)])
    return density / density.sum()


def stretch_figures(model, normalize: str, demo, pipe, stretch: tuple[int, int]) -> dict:
    """Eq. 3's pose at ``m-`` against the demo at that phase, the chord's speed, and the
    component eq. 3 picks there."""
    lo, hi = stretch
    raw = lopal.fit([demo], "lp-gmr", normalize=normalize, eq3=model.eq3).reference()
    arc = pipe.project(raw.poses[:, :3])[1]
    demo_arc = np.interp(raw.phase[lo], phase(demo.poses), pipe.project(demo.poses[:, :3])[1])
    seconds = (hi - lo) / (len(raw) - 1) * model.duration
    h = responsibilities(model.gmm, [raw.phase[lo], min(raw.performance[lo], 1.0)])
    k = int(h.argmax())
    l_std = np.sqrt(model.gmm.covariances[:, 1, 1])
    near = np.argsort(np.abs(model.gmm.means[:, 0] - raw.phase[lo]))[:4]
    return {"arc": 1e3 * arc[lo], "demo_arc": 1e3 * demo_arc,
            "chord": 1e3 * np.linalg.norm(raw.poses[hi, :3] - raw.poses[lo, :3]) / seconds,
            "phase_lo": raw.phase[lo], "l_ref": raw.performance[lo],
            "k_phase": model.gmm.means[k, 0], "k_l_std": l_std[k], "h": h[k],
            "near_l": model.gmm.means[near, 1], "near_l_std": l_std[near], "near_h": h[near].sum()}


def report(normalize: str, eq3: str, demo, pipe) -> list[str]:
    """The lines of one configuration."""
    model = lopal.fit([demo], "lp-gmr+i", normalize=normalize, eq3=eq3)
    policy = model.policy()
    performance, progress, j = autonomous_episode(model, {})
    frictionless, _, _ = autonomous_episode(model, {"joint_friction": False})
    penalised = float(pipe.penalties(policy.reference.poses).mean())
    lines = [f"{normalize:9s} {eq3:5s}: autonomous {performance:5.1f} % (progress "
             f"{progress:.3f}; without joint friction {frictionless:5.1f} %), reference "
             f"penalised {penalised:.3f}"]
    if j == len(policy.reference) - 1:
        return [*lines, "    reached the reference's end"]
    f = step_figures(model, policy.reference, pipe, j)
    lines.append(f"    stopped at j = {j}: v_ref {f['v']:.1f} mm/s, s {f['s']:.2f}, "
                 f"feed-forward {f['ff']:.1f} mm/s, rotation share {f['rot']:.2f}, "
                 f"gap {f['gap']:.1f} mm")
    stretch = interpolation_stretch(policy.reference.performance, j, model.l_th)
    if stretch is None:
        return [*lines, "    j is not interpolated by eq. 4"]
    g = stretch_figures(model, normalize, demo, pipe, stretch)
    return [*lines,
            f"    eq. 4 stretch m- = {stretch[0]}, m+ = {stretch[1]}: eq. 3's pose at m- "
            f"{g['arc']:.1f} mm along the pipe (the demo at that phase: {g['demo_arc']:.1f}),"
            f" chord {g['chord']:.1f} mm/s",
            f"    eq. 3 at m- (phase {g['phase_lo']:.3f}, l_ref {g['l_ref']:.2f}): component of "
            f"mean phase {g['k_phase']:.3f}, l std {g['k_l_std']:.3f}, responsibility "
            f"{g['h']:.2f}; the 4 nearest in phase: l {np.round(g['near_l'], 2).tolist()}, "
            f"l std {np.round(g['near_l_std'], 3).tolist()}, responsibility {g['near_h']:.2f}"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.parse_args(argv)
    demo = initial_demonstration(TeachingConfig())
    env = make_env(TeachingConfig())
    pipe = env.unwrapped.pipe
    env.close()
    arc = pipe.project(demo.poses[:, :3])[1]
    seconds = len(demo) * demo.dt
    print(f"initial demonstration: {len(demo)} samples ({seconds:.1f} s, "
          f"{1e3 * (arc.max() - arc.min()) / seconds:.0f} mm/s along the pipe), penalised "
          f"{demo.penalties.mean():.3f}")
    for normalize, eq3 in CONFIGS:
        print("\n".join(report(normalize, eq3, demo, pipe)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
