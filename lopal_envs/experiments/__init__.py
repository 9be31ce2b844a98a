"""The paper's studies, kept apart from the environments (which never import this package).

=================  ===================================================================
``units``          what the runner and its backends exchange: units, results, the
                   study and backend protocols, one BLAS thread per worker
``local_backend``  the backends of this machine: this process, a spawned pool
``ray_backend``    the runner's Ray backend (imported only for ``--backend ray``)
``backends``       ``make_backend``: the backend of ``--backend`` / ``--jobs``
``runner``         the one resumable runner: exactly-once rows, claims, failures,
                   progress, shutdown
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
