"""Parameter presets of the four LOPAL methods: the project's defaults and the paper's.

:data:`PARAMETERS` is the one table of every parameter of
:func:`lopal.methods.fit_trajectory_model` and of the DS policy it hands to
:meth:`~lopal.methods.TrajectoryModel.policy`, with its value in each preset:

- ``"default"`` (also ``preset=None``): the project's defaults, chosen by the ablation
  study on held-out tracks (``scripts/ablation_study.py``) and, since 0.4.0 for ``l_th``
  and ``performance_bandwidth``, on the imperfection benchmark with closed-loop checks
  (``docs/fidelity.md``, ``docs/fidelity_candidates.md``);
- ``"paper"``: the method as the paper writes it (Sec. II-III, Algorithms 1-2 and
  Table I): K = 95, q = 3, l_th = 0.7, eq. 3 conditioned on the unclipped ``l_ref``,
  a single-pass 2nd-order Butterworth at 2 Hz, the nearest reference sample of the
  whole reference at every step (eq. 5), Table I's DS gains.

``lopal.fit(demos, method, preset="paper", **params)``: explicit ``params`` override
the preset. Policy parameters given to ``fit`` (or set by a preset) become the model's
policy defaults; ``model.policy(**params)`` overrides them in turn.
"""

from __future__ import annotations

from lopal.ds import DELTA, K_DS_ROTATION, K_DS_TRANSLATION, S_MIN
from lopal.performance import DEFAULT_ROTATION_LENGTH

__all__ = ["PARAMETERS", "POLICY_PARAMETERS", "PRESETS", "preset_table", "resolve_preset"]

#: ``name: (applies to, project default, paper, meaning)``; "applies to" is ``"fit"``
#: (:func:`lopal.methods.fit_trajectory_model`) or ``"policy"`` (:class:`lopal.DSPolicy`,
#: through :meth:`lopal.methods.TrajectoryModel.policy`).
PARAMETERS = {
    # ---- Algorithm 1: encoding (Sec. II-A)
    "n_samples": ("fit", "auto", "median",
                  "samples per demo after alignment; 'auto': median demo length clipped to "
                  "[100, 200]; 'median': the median demo length (no down-sampling)"),
    "n_components": ("fit", "auto", 95,
                     "K (Table I, the FR3 pipe: 95; car: assumed; at most the samples left); "
                     "'auto': 95 for <= 3-D poses (car), clip(n_samples // 5, 4, 40) for 6-D "
                     "(pipe); 'bic': lowest BIC, K in 1..95"),
    "q": ("fit", 3, 3, "half-window of eq. 1 (Table I, the FR3 pipe; car: assumed)"),
    "performance_source": ("fit", "penalty", "penalty",
                           "eq. 1's p (Sec. II-A: binary or continuous): 'penalty' the "
                           "demos' penalties, 'quality' 1 - their continuous quality "
                           "(p-gmr's prune_threshold then keeps quality >= 1 - it)"),
    "normalize": ("fit", "all", "range",
                  "NormalizeData before EM (paper: not said how): 'all' z-scores every "
                  "dimension; 'auto' is 'range' for <= 3-D poses (car), 'all' for 6-D "
                  "(pipe); 'range' scales every pose dimension to [0, 1], phase and l "
                  "(in [0, 1] by definition) as they are; 'all-but-l' every one but l; "
                  "'none' fits the data as given (docs/imperfection.md)"),
    "reg_covar": ("fit", 1e-4, 1e-4, "EM covariance floor: a fraction of each "
                  "standardized dimension's variance, data units^2 for the others "
                  "(paper: not stated)"),
    "prune_threshold": ("fit", 0.0, 0.0, "p-gmr drops aligned samples with a larger penalty"),
    "rotation_length": ("fit", DEFAULT_ROTATION_LENGTH, DEFAULT_ROTATION_LENGTH, "m/rad of orientation in the phase distance and "
                        "the DS search (paper: not stated)"),
    "dt": ("fit", None, None, "sample period (s); None: each demo's own dt, else 1/50"),
    "random_state": ("fit", 0, 0, "seed of EM's k-means++ initialisation"),
    "n_init": ("fit", 1, 1, "EM restarts"),
    "em": ("fit", "batched", "batched",
           "EM implementation: 'batched' (lopal.em, all components per array call) or "
           "'sklearn' (scikit-learn's GaussianMixture, the reference); the same algorithm "
           "and seeding, results equal to rounding"),
    # ---- eq. 2-3: generating (Sec. II-B)
    "eq3": ("fit", "widen", "paper",
            "what eq. 3 conditions on: 'paper' [phase, l_ref] (l_ref unclipped), 'clip' "
            "[phase, min(l_ref, 1)], 'widen' [phase, l_ref] with every component's l "
            "variance widened by performance_bandwidth^2"),
    "performance_bandwidth": ("fit", "auto", 0.3,
                              "std added to l for eq3='widen'; 'auto' (since 0.4.0; 0.3 "
                              "before): 0.1 for <= 3-D poses (car), 0.3 for 6-D (pipe), "
                              "measured in docs/fidelity_candidates.md"),
    # ---- eq. 4 and its low-pass (Sec. III-A, lp-gmr+i)
    "l_th": ("fit", 0.9, 0.7, "eq. 4 threshold (Table I, the FR3 pipe: 0.7; 0.9 since "
             "0.4.0, measured in docs/fidelity_candidates.md)"),
    "lowpass": ("fit", "zero-phase", "single-pass",
                "2nd-order Butterworth after eq. 4: 'single-pass' (sosfilt, the paper's), "
                "'zero-phase' (filtfilt, forward and backward), 'none'"),
    "cutoff_hz": ("fit", 2.0, 2.0, "low-pass cutoff (Sec. III-A, Algorithm 2: 2 Hz; car: "
                  "assumed)"),
    "lowpass_rate": ("fit", "reference", "reference",
                     "sampling rate (Hz) the low-pass assumes; 'reference': (M - 1) / "
                     "duration, the rate at which the reference is timed"),
    # ---- eq. 5-6: the DS policy (Sec. III-B)
    "search_window": ("policy", "auto", None,
                      "eq. 5's nearest sample: None searches the whole reference (k-d tree) "
                      "every step, as the paper; an int (or 'auto' = max(10, M // 20)) "
                      "searches that many samples forward from the last index"),
    "k_ds_translation": ("policy", K_DS_TRANSLATION, K_DS_TRANSLATION, "k_DS,t (1/s, Table I); envs may advertise "
                         "their own (car: 10)"),
    "k_ds_rotation": ("policy", K_DS_ROTATION, K_DS_ROTATION, "k_DS,r (1/s, Table I)"),
    "delta": ("policy", DELTA, DELTA,
              "eq. 6 lookahead, reference samples (Table I, the FR3 pipe; car: assumed)"),
    "s_min": ("policy", S_MIN, S_MIN,
              "eq. 6 minimum speed scale (Table I, the FR3 pipe; car: assumed; 0.2 "
              "completes fewer laps, measured in docs/fidelity_candidates.md)"),
}

#: Names of the parameters that act on the policy, not on the fit.
POLICY_PARAMETERS = tuple(name for name, row in PARAMETERS.items() if row[0] == "policy")

#: ``PRESETS[preset][name]``: the value of every parameter in each preset.
PRESETS = {
    "default": {name: row[1] for name, row in PARAMETERS.items()},
    "paper": {name: row[2] for name, row in PARAMETERS.items()},
}


def resolve_preset(preset, params: dict) -> tuple[dict, dict]:
    """The fit and policy parameters of ``preset`` with ``params`` overriding it.

    Parameters
    ----------
    preset : {None, "default", "paper"}
        None is "default".
    params : dict
        Explicit parameters (any of :data:`PARAMETERS`).

    Returns
    -------
    fit_params, policy_params : dict
        Every fit parameter; every policy parameter.

    Raises
    ------
    ValueError
        On an unknown preset.
    TypeError
        On an unknown parameter (the message lists the known ones).
    """
    name = "default" if preset is None else preset
    if name not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; expected one of "
                         f"{', '.join(repr(p) for p in PRESETS)} or None")
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise TypeError(f"unknown parameter(s) {', '.join(unknown)}; known: "
                        f"{', '.join(PARAMETERS)}")
    merged = {**PRESETS[name], **params}
    fit_params = {k: v for k, v in merged.items() if k not in POLICY_PARAMETERS}
    policy_params = {k: v for k, v in merged.items() if k in POLICY_PARAMETERS}
    return fit_params, policy_params


def preset_table() -> str:
    """:data:`PARAMETERS` as a Markdown table (shown in ``docs/fidelity.md``)."""
    def cell(value):
        return f"`{value!r}`" if value is not None else "`None`"

    lines = ["| parameter | applies to | `preset=None` / `\"default\"` | `preset=\"paper\"` | meaning |",
             "|---|---|---|---|---|"]
    for name, (where, default, paper, meaning) in PARAMETERS.items():
        lines.append(f"| `{name}` | {where} | {cell(default)} | {cell(paper)} | {meaning} |")
    return "\n".join(lines)
