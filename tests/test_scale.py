"""Sequences convert in parallel: in worker processes, and on a Dask cluster through --scheduler."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.errors import UnreachableError
from marslgpr_data.h5 import open_sequence


def _same_outputs(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.glob("*.h5"))
    assert names == sorted(p.name for p in b.glob("*.h5")) and len(names) == 2
    for name in names:
        with open_sequence(a / name) as fa, open_sequence(b / name) as fb:
            for dataset in ("gpr/traces", "aligned/position", "imu/stamps"):
                np.testing.assert_array_equal(fa.read(dataset), fb.read(dataset))


def test_workers_give_the_same_files(world: Path, tmp_path: Path) -> None:
    serial = convert(world, tmp_path / "serial", fmt="ros1")
    parallel = convert(world, tmp_path / "parallel", fmt="ros1", workers=2)
    assert [r.status for r in serial] == [r.status for r in parallel] == ["converted"] * 2
    _same_outputs(tmp_path / "serial", tmp_path / "parallel")


def test_dask_scheduler(world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    distributed = pytest.importorskip(
        "distributed", reason="Dask is an optional extra: pip install 'marslgpr-data[dask]'"
    )
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, processes=True) as cluster:
        code = main(
            [
                "convert",
                str(world),
                str(tmp_path / "dask"),
                "--format",
                "ros1",
                "--scheduler",
                cluster.scheduler_address,
            ]
        )
    assert code == 0, capsys.readouterr().err
    convert(world, tmp_path / "local", fmt="ros1")
    _same_outputs(tmp_path / "local", tmp_path / "dask")


def test_unreachable_scheduler_is_a_clear_error(world: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    with pytest.raises(UnreachableError, match=r"cannot reach the Dask scheduler at tcp://127\.0\.0\.1:9") as caught:
        convert(world, tmp_path / "x", scheduler="tcp://127.0.0.1:9", scheduler_timeout_s=1.0)
    assert caught.value.exit_code == 1  # the system failed, not the command line
    assert not list((tmp_path / "x").glob("*.h5"))
