"""Scale-out on Dask: a campaign on a 2-worker LocalCluster gives the local campaign's outcomes;
an unreachable scheduler is a clear error that leaves the store untouched."""

import socket
import time

import pytest
from trials_helpers import make_cfg, outcomes

from autoinsert.trials.campaign import run_campaign

distributed = pytest.importorskip("distributed", reason="the dask extra: pip install 'autoinsert[dask]'")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0") as c:
        yield c


def test_dask_and_local_campaigns_with_the_same_seed_agree(tmp_path, cluster):
    cfg = make_cfg(n=60, seed=2024, clearances_m=(0.0007, 0.0015))
    local = run_campaign(cfg, tmp_path / "local.db", workers=2, progress=False)
    dask = run_campaign(cfg, tmp_path / "dask.db", executor="dask", scheduler=cluster.scheduler_address,
                        progress=False)
    assert local.complete and dask.complete and dask.ran == 120
    assert "Dask on tcp://" in dask.executor
    assert outcomes(tmp_path / "dask.db") == outcomes(tmp_path / "local.db")
    for key in ("n", "successes", "success_rate", "wilson95", "failure_modes", "peak_force_max_n"):
        assert dask.summary[key] == local.summary[key]
    # and a dask campaign resumes what a local one started, into the same store
    more = make_cfg(n=80, seed=2024, clearances_m=(0.0007, 0.0015))
    ext = run_campaign(more, tmp_path / "local.db", executor="dask", scheduler=cluster.scheduler_address,
                       progress=False)
    assert (ext.skipped, ext.ran, ext.summary["n"]) == (120, 40, 160)


def test_dask_without_a_scheduler_starts_its_own_local_cluster(tmp_path):
    cfg = make_cfg(n=12, seed=11)
    run = run_campaign(cfg, tmp_path / "own.db", executor="dask", workers=2, progress=False)
    assert run.complete and "Dask on a LocalCluster, 2 worker processes" in run.executor
    run_campaign(cfg, tmp_path / "local.db", workers=1, progress=False)
    assert outcomes(tmp_path / "own.db") == outcomes(tmp_path / "local.db")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_a_clear_error_and_no_store(tmp_path):
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    with pytest.raises(ValueError, match=f"cannot reach the Dask scheduler at {address} within 1 s"):
        run_campaign(make_cfg(n=5), tmp_path / "t.db", executor="dask", scheduler=address, connect_timeout_s=1.0,
                     progress=False)
    assert time.monotonic() - t0 < 15
    assert not any(tmp_path.iterdir())  # no store was created


def test_a_malformed_scheduler_address(tmp_path):
    with pytest.raises(ValueError, match="--scheduler: expected an address such as tcp://HOST:8786"):
        run_campaign(make_cfg(n=5), tmp_path / "t.db", executor="dask", scheduler="nowhere", progress=False)
    assert not any(tmp_path.iterdir())


def test_dask_and_local_agree_on_real_kinematic_insertions(tmp_path, cluster):
    """The same, with the real trial (the exploratory tree on the kinematic simulator), not the scripted double:
    outcomes, simulated times and peak forces are the same numbers, whichever process ran them."""
    from autoinsert.trials.campaign import CampaignConfig
    from autoinsert.trials.spec import Misalignment, parse_misalign

    cfg = CampaignConfig(tree="exploratory", sim="kinematic", n=4, clearances_m=(0.001,),
                         misalignment=Misalignment(parse_misalign("x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg")),
                         seed=5)
    local = run_campaign(cfg, tmp_path / "local.db", workers=2, progress=False)
    dask = run_campaign(cfg, tmp_path / "dask.db", executor="dask", scheduler=cluster.scheduler_address,
                        progress=False)
    assert local.complete and dask.complete and dask.ran == 4
    assert outcomes(tmp_path / "dask.db") == outcomes(tmp_path / "local.db")
    assert local.summary["successes"] == 4  # seated, as the kinematic benchmark says they are
