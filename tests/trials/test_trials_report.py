"""The report: PNG plots and an index.html that shows them, with a table comparing the trees."""

import re

import pytest
from trials_helpers import make_cfg

from autoinsert.trials.campaign import run_campaign
from autoinsert.trials.report import PLOTS, write_report
from autoinsert.trials.store import StoreError



@pytest.fixture(scope="module")
def store(tmp_path_factory):
    db = tmp_path_factory.mktemp("report") / "t.db"
    run_campaign(make_cfg(n=60, clearances_m=(0.0006, 0.001, 0.002)), db, workers=2, progress=False)
    run_campaign(make_cfg(n=40, tree="spiral", seed=3), db, workers=2, progress=False)
    return db


def test_report_writes_pngs_and_an_index_that_shows_them(store, tmp_path):
    before = store.read_bytes()
    out = write_report(store, tmp_path / "report")
    assert store.read_bytes() == before
    names = [name for name, _ in PLOTS]
    for name in names:
        data = (tmp_path / "report" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    html = (tmp_path / "report" / "index.html").read_text()
    assert sorted(re.findall(r'<img src="([^"]+)"', html)) == sorted(names)
    assert "exploratory" in html and "spiral" in html and "Wilson 95 %" in html
    assert "sweep points" in html  # the 3-clearance campaign lists its points
    assert "http" not in html  # self-contained: no external resources
    assert [c["tree"] for c in out["campaigns"]] == ["exploratory", "spiral"]
    assert [c["n"] for c in out["campaigns"]] == [180, 40]


def test_report_of_one_campaign(store, tmp_path):
    out = write_report(store, tmp_path / "r", campaigns=[2])
    assert [c["tree"] for c in out["campaigns"]] == ["spiral"]
    with pytest.raises(StoreError, match="has no campaign 9"):
        write_report(store, tmp_path / "r2", campaigns=[9])
    assert not (tmp_path / "r2").exists()


def test_report_of_a_missing_store_creates_nothing(tmp_path):
    with pytest.raises(StoreError, match="no trial store at"):
        write_report(tmp_path / "absent.db", tmp_path / "r")
    assert not (tmp_path / "absent.db").exists() and not (tmp_path / "r").exists()
