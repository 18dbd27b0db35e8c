"""The cluster path: the harness on a Dask cluster through joblib gives exactly the local results."""

import json

import distributed
import joblib

from evaluate.cli import main

ARGV = ["table2", "--controllers", "pd,ctc,t1-fctc", "--methods", "max", "--seeds", "2", "--duration", "0.05"]


def _runs(out):
    runs = json.loads((out / "results.json").read_text())["runs"]
    return {r["key"]: {k: v for k, v in r.items() if k not in ("wall_time_s", "model")} for r in runs}


def test_table2_on_a_dask_local_cluster_equals_the_local_run(tmp_path):
    assert main([*ARGV, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster), joblib.parallel_config(backend="dask"):
        assert main([*ARGV, "--jobs", "2", "--out", str(tmp_path / "dask")]) == 0
    local, dask = _runs(tmp_path / "local"), _runs(tmp_path / "dask")
    assert len(local) == 12 and local == dask
