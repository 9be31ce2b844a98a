"""Analysis of the teaching study (Sec. V-C): summaries, paired statistics, claims, plots."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lopal_envs.experiments import leaderboard, statistics
from lopal_envs.experiments.metrics import study_metrics
from lopal_envs.experiments.teaching.config import ENV_ID

__all__ = [
    "CLAIMS",
    "Claim",
    "MEAN_OF_TRIALS",
    "CLAIM_COLUMNS",
    "STAT_COLUMNS",
    "check_claims",
    "per_participant",
    "plot_teaching",
    "teaching_statistics",
    "write_reports",
]

STAT_COLUMNS = ["comparison", "trial"] + statistics.STATISTICS_COLUMNS
CLAIM_COLUMNS = ["group", "claim", "trial", "median_low", "median_high", "r", "ci_low",
                 "ci_high", "p_value", "n_pairs", "direction", "holds", "paper"]

#: Effort and attention metrics compared as each participant's mean over trials 1..T.
MEAN_OF_TRIALS = ("user_energy", "user_correction_time", "user_impulse",
                  "user_force_sq_integral", "user_cocontraction_time", "user_corrections",
                  "led_red_unattended_time", "friction_energy")


def per_participant(rows, metric: str, trials=None) -> list[dict]:
    """Mean of ``metric`` over ``trials`` (default: the teaching trials 1..T) per
    (mode, participant)."""
    values: dict[tuple, list[float]] = {}
    for row in rows:
        trial = int(row["trial"])
        if (trials is None and trial == 0) or (trials is not None and trial not in trials):
            continue
        values.setdefault((row["mode"], row["participant"]), []).append(
            leaderboard.parse_float(row[metric]))
    return [{"env": ENV_ID, "mode": m, "participant": p, metric: float(np.mean(v))}
            for (m, p), v in values.items()]


def teaching_statistics(rows, modes, *, n_resamples: int = 9999) -> list[dict]:
    """The paper's comparisons between teaching modes (Wilcoxon, rank-biserial r, CI).

    - every metric of :data:`MEAN_OF_TRIALS`: each participant's mean over the teaching
      trials (``user_energy``: the paper's Fig. 10);
    - ``user_peak_force`` of trial 1 (the trial that needed the most correction);
    - ``performance`` after every trial (trial 0: the initial model).

    Pairs are participants; ``r > 0`` means ``method_a`` (the mode listed first) has
    the larger values.
    """
    rows = list(rows)
    kwargs = dict(method_column="mode", pair_columns=("participant",), methods=list(modes),
                  n_resamples=n_resamples)
    out = []
    for metric in MEAN_OF_TRIALS:
        for r in statistics.compare_methods(per_participant(rows, metric), metric,
                                            group_columns=("env",), **kwargs):
            out.append({**r, "comparison": f"{metric} (mean of trials)", "trial": "1-T"})
    first = [r for r in rows if int(r["trial"]) == 1]
    for r in statistics.compare_methods(first, "user_peak_force", group_columns=("trial",),
                                        **kwargs):
        out.append({**r, "comparison": "user_peak_force (trial 1)"})
    for r in statistics.compare_methods(rows, "performance", group_columns=("trial",),
                                        **kwargs):
        out.append({**r, "comparison": "performance (autonomous)"})
    return out


@dataclass(frozen=True)
class Claim:
    """One claim of Sec. V-C: ``low`` has the lower values of ``comparison``.

    ``trial`` None: the comparison's only trial group; ``"each"``: one claim per
    teaching trial present in the statistics.
    """

    group: str
    comparison: str
    low: str
    high: str
    paper: str
    trial: str | None = None


_ENERGY = "p < 0.023, smallest |r| = 0.89, CI [0.50, 1.00] (Fig. 10)"
_PHYSICAL = ("NASA-TLX physical demand lower: p < 0.028, smallest |r| = 0.83, "
             "CI [0.21, 0.97]")
_MENTAL = "NASA-TLX mental demand lower: p < 0.027, smallest |r| = 0.90, CI [0.35, 0.99]"

#: Every claim of Sec. V-C on teaching, with its proxies where the paper asked people.
CLAIMS = (
    *(Claim("energy", "user_energy (mean of trials)", low, high, _ENERGY)
      for low in ("sa-p-gmr", "lopal") for high in ("gc", "sa-gmr")),
    Claim("peak force", "user_peak_force (trial 1)", "lopal", "sa-p-gmr",
          "p = 0.039, |r| = 0.83, CI [0.17, 1.00]"),
    *(Claim("physical demand", f"{metric} (mean of trials)", low, high, _PHYSICAL)
      for metric in ("user_impulse", "user_force_sq_integral")
      for low in ("sa-p-gmr", "lopal") for high in ("gc", "sa-gmr")),
    *(Claim("mental demand", f"{metric} (mean of trials)", "lopal", high, _MENTAL)
      for metric in ("user_corrections", "led_red_unattended_time")
      for high in ("sa-gmr", "sa-p-gmr")),
    Claim("LfD performance", "performance (autonomous)", "sa-gmr", "lopal",
          "LOPAL learns from its trials, SA + GMR learns inefficiently (Sec. V-C)",
          trial="each"),
)


def check_claims(stats_rows) -> list[dict]:
    """For each of :data:`CLAIMS`: the measured medians, r, CI, p and whether it holds
    (the claimed lower mode has the lower median and p < 0.05). Claims whose modes or
    metrics were not run are left out."""
    out = []
    for claim in CLAIMS:
        match = [r for r in stats_rows if r["comparison"] == claim.comparison
                 and {r["method_a"], r["method_b"]} == {claim.low, claim.high}]
        if claim.trial == "each":
            match = [r for r in match if str(r["trial"]) != "0"]
        for r in match:
            flip = r["method_a"] != claim.low
            median_low = r["median_b"] if flip else r["median_a"]
            median_high = r["median_a"] if flip else r["median_b"]
            effect = -r["r"] if flip else r["r"]
            ci = (-r["ci_high"], -r["ci_low"]) if flip else (r["ci_low"], r["ci_high"])
            direction = median_low < median_high
            out.append({"group": claim.group,
                        "claim": f"{claim.comparison}: {claim.low} < {claim.high}",
                        "trial": r["trial"], "paper": claim.paper,
                        "median_low": median_low, "median_high": median_high, "r": effect,
                        "ci_low": ci[0], "ci_high": ci[1], "p_value": r["p_value"],
                        "n_pairs": r["n_pairs"], "direction": direction,
                        "holds": bool(direction and r["p_value"] < 0.05)})
    return out


def plot_teaching(rows, modes, out_dir) -> list[Path]:
    """Energy per mode (the paper's Fig. 10) and autonomous performance per trial."""
    from lopal_envs.experiments.plots import plt

    out_dir = Path(out_dir)
    rows = list(rows)
    paths = []
    energy = per_participant(rows, "user_energy")
    fig, ax = plt.subplots(figsize=(5, 3.5))
    data = [[e["user_energy"] for e in energy if e["mode"] == m] for m in modes]
    ax.boxplot(data, tick_labels=list(modes))
    for i, values in enumerate(data, start=1):
        ax.scatter(np.full(len(values), i), values, s=12, alpha=0.7)
    ax.set_ylabel("user energy per trial (J)")
    ax.set_title("Energy injected by the participants")
    fig.tight_layout()
    paths.append(out_dir / "user_energy.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for mode in modes:
        by_trial: dict[int, list[float]] = {}
        for r in rows:
            if r["mode"] == mode:
                by_trial.setdefault(int(r["trial"]), []).append(
                    leaderboard.parse_float(r["performance"]))
        trials = sorted(by_trial)
        mean = np.array([np.nanmean(by_trial[t]) for t in trials])
        std = np.array([np.nanstd(by_trial[t]) for t in trials])
        ax.errorbar(trials, mean, yerr=std, marker="o", capsize=3, label=mode)
    ax.set_xlabel("teaching trial (0: initial demonstration)")
    ax.set_ylabel("pipe traced without penalty (%)")
    ax.set_title("Autonomous execution after each trial")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "performance_per_trial.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def write_reports(rows, modes, out: Path, *, plots: bool = True,
                  n_resamples: int = 9999) -> dict:
    """``summary.csv``, ``statistics.csv``, ``claims.csv`` and the plots of a finished run."""
    metrics = [m.name for m in study_metrics("teaching") if m.summary and not m.timing]
    summary = statistics.summarize(rows, metrics, group_columns=("mode", "trial"))
    leaderboard.write_csv(out / "summary.csv", summary,
                          ["mode", "trial", "metric", "n", "mean", "std", "median", "q25",
                           "q75"])
    stats = teaching_statistics(rows, modes, n_resamples=n_resamples)
    leaderboard.write_csv(out / "statistics.csv", stats, STAT_COLUMNS)
    claims = check_claims(stats)
    leaderboard.write_csv(out / "claims.csv", claims, CLAIM_COLUMNS)
    figures = plot_teaching(rows, modes, out) if plots else []
    return {"summary": summary, "statistics": stats, "claims": claims, "figures": figures}
