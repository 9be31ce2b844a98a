"""The paper's studies, kept apart from the environments (which never import this package).

=================  ===================================================================
``runner``         the one resumable runner: units, backends (this process, a spawned
                   pool), exactly-once rows, claims, failures, progress, shutdown
``ray_backend``    the runner's Ray backend (imported only for ``--backend ray``)
``leaderboard``    the leaderboard CSV: one schema mechanism, file lock, key index
``metrics``        the metric registry (each column declared once) and its maths
``provenance``     content hashes of demonstrations
``contract``       the env members the studies rely on, as a ``typing.Protocol``
``statistics``     Wilcoxon signed-rank, rank-biserial r, bootstrap CI, summaries
``plots``          the paper's figures (imported on use: it loads matplotlib)
``lfd``            the incremental LfD protocol (Sec. IV, and the pipe's datasets)
``teaching``       the teaching study (Sec. V): ``config``, ``run``, ``analysis``
=================  ===================================================================

See ``docs/experiments.md``.
"""
