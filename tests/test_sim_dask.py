"""simulate on Dask (issue 20 §6): participants in chunks with their own seeds give the same
bytes as the in-process run, on threads, on an existing cluster and as the installed program
with worker processes."""

import os
import subprocess
import sys

import pytest
from clirun import run_cli
from sim_fixtures import tiny_circuit

import assistme_study as am

pytest.importorskip("distributed")


def _files(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return tiny_circuit(tmp_path_factory.mktemp("circ"))


@pytest.fixture(scope="module")
def local(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "out"
    am.simulate_study(5, seed=4, circuit=tiny).write(out)
    return _files(out)


def test_two_thread_workers_give_the_same_bytes(tiny, local, tmp_path):
    # chunks of 2 participants: three tasks, each with its participants' own seeds
    res = am.simulate_study(5, seed=4, circuit=tiny, workers=2, chunk_size=2, processes=False,
                            timeout=120)
    res.write(tmp_path / "out")
    got = _files(tmp_path / "out")
    assert sorted(got) == sorted(local)
    for name, blob in local.items():
        assert got[name] == blob, name


def test_an_existing_cluster_gives_the_same_bytes(tiny, local, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        res = am.simulate_study(5, seed=4, circuit=tiny, scheduler=cluster.scheduler_address,
                                chunk_size=3, timeout=120)
    res.write(tmp_path / "out")
    assert _files(tmp_path / "out") == local


def test_the_program_with_two_worker_processes_gives_the_same_bytes(tiny, tmp_path):
    here = tmp_path / "here"
    r = run_cli("simulate", "--participants", "3", "--seed", "2", "--circuit", str(tiny),
                "--out", str(here))
    assert r.returncode == 0, r.stderr
    there = tmp_path / "there"
    # a child process: the workers are processes of their own (generous limit: a loaded
    # machine starts them slowly)
    p = subprocess.run([sys.executable, "-m", "assistme_study", "simulate", "--participants",
                        "3", "--seed", "2", "--circuit", str(tiny), "--workers", "2",
                        "--chunk-size", "1", "--out", str(there)],
                       capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONWARNINGS": "error::RuntimeWarning"})
    assert p.returncode == 0, p.stderr
    assert _files(there) == _files(here)
