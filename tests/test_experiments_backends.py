"""The runner's backends: one BLAS thread wherever a unit runs, ``--jobs``' default."""

import pytest
from threadpoolctl import threadpool_info

from lopal_envs.experiments import leaderboard
from lopal_envs.experiments.backends import available_cores, make_backend
from lopal_envs.experiments.local_backend import InProcessBackend, ProcessPoolBackend
from lopal_envs.experiments.runner import run_study
from lopal_envs.experiments.units import Unit, UnitResult


class _BlasStudy:
    """Units whose row records the BLAS threads the unit ran with (``steps``)."""

    schema = leaderboard.Schema.for_study("rlpd", ("env", "seed"))

    def __init__(self, n):
        self.n = n

    def plan(self):
        return [Unit(f"unit {i}", ((f"e{i}", "0"),), i) for i in range(self.n)]

    def open(self):
        return None

    def close(self, context):
        pass

    def run(self, spec, todo, context):
        blas = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
        row = {c: "nan" for c in self.schema.columns}
        row.update(env=f"e{spec}", seed=0, steps=max(blas))
        return UnitResult(rows=[row])


@pytest.mark.parametrize("backend", [InProcessBackend, lambda: ProcessPoolBackend(2)],
                         ids=["driver", "pool"])
def test_units_run_with_one_blas_thread(tmp_path, backend):
    board = tmp_path / "lb.csv"
    assert run_study(_BlasStudy(3), board, backend=backend(), progress=False) == []
    assert [row["steps"] for row in leaderboard.read_rows(board)] == ["1"] * 3


def test_jobs_default_to_the_cores_available(tmp_path, capsys):
    backend = make_backend("local", jobs=None)
    cores = available_cores()
    assert backend.capacity == cores
    assert isinstance(backend, InProcessBackend if cores == 1 else ProcessPoolBackend)
    run_study(_BlasStudy(4), tmp_path / "lb.csv", backend=InProcessBackend())
    assert "rlpd: 4 units on 1 worker" in capsys.readouterr().err  # the progress line
