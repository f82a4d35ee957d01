"""Shared helpers of the campaign tests (and of benchmarks/store_stress.py): the scripted double by path, small
campaign configs, stored and expected outcomes, campaigns started as separate processes."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from autoinsert.trials.campaign import CampaignConfig
from autoinsert.trials.spec import Misalignment, parse_misalign

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
DOUBLE = f"{HERE / 'doubles.py'}:scripted_trial"
FAULTY = f"{HERE / 'doubles.py'}:faulty_trial"


def make_cfg(n: int = 40, *, seed: int = 7, trial_fn: str = DOUBLE, clearances_m=(0.001,), sleep_s: float = 0.001,
             tree: str = "exploratory", dist: str = "uniform", sweep=()) -> CampaignConfig:
    return CampaignConfig(tree=tree, sim="kinematic", n=n, clearances_m=tuple(clearances_m),
                          misalignment=Misalignment(parse_misalign("x=10mm,y=10mm,z=5mm,roll=1deg,pitch=1deg,yaw=2deg"),
                                                    dist),
                          seed=seed, config_json=f'{{"sleep_s": {sleep_s}}}', sweep=tuple(sweep), trial_fn=trial_fn)


def outcomes(store_path, campaign_id=None) -> dict[tuple[int, int], tuple]:
    """(point, index) -> (seed, misalignment, outcome) of a stored campaign (the only one if not given)."""
    from autoinsert.trials.store import TrialStore

    with TrialStore.open(store_path, readonly=True) as st:
        cid = campaign_id if campaign_id is not None else st.campaigns()[-1].id
        return {(r.point, r.trial_index): (r.spec.seed, r.spec.misalign, r.result.outcome()) for r in st.trials(cid)}


def expected(cfg: CampaignConfig) -> dict[tuple[int, int], tuple]:
    """What every trial of the campaign must give, computed here, one by one: (point, index) -> (seed,
    misalignment, outcome)."""
    from autoinsert.trials.worker import run_one

    out = {}
    for k, _ in enumerate(cfg.points()):
        for i in range(cfg.n):
            spec = cfg.spec(k, i)
            out[(k, i)] = (spec.seed, spec.misalign, run_one(cfg.trial_fn, spec)[0].outcome())
    return out


def trials_argv(db: Path, n: int, *, seed: int = 5, sleep_s: float = 0.002, workers: int = 1) -> list[str]:
    """``autoinsert trials`` of the scripted double into ``db`` (the same campaign as ``make_cfg`` with these)."""
    return ["trials", "exploratory", "--n", str(n), "--workers", str(workers), "--trial", DOUBLE,
            "--seed", str(seed), "--config", f'{{"sleep_s": {sleep_s}}}', "--store", str(db), "--no-progress"]


_LAUNCHER = textwrap.dedent("""
    import os, sys, time
    if __name__ == "__main__":  # the pool's spawned workers import this file too
        go = sys.argv[1]
        from autoinsert import cli  # imported before the start line, so both start together
        open(f"{go}.{os.getpid()}.ready", "w").close()
        while not os.path.exists(go):
            time.sleep(0.002)
        sys.exit(cli.main(sys.argv[2:]))
""")


def start_cli(work: Path, argv: list[str], go: Path | None = None) -> subprocess.Popen:
    """``autoinsert <argv>`` in a new process (and session) in ``work``, started once ``go`` exists (None: at
    once); it leaves ``<go>.<pid>.ready`` when it has imported the CLI."""
    script = work / "launch.py"
    if not script.exists():
        script.write_text(_LAUNCHER)
    go = go if go is not None else work / "go-now"
    if go.name == "go-now":
        go.touch()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, str(script), str(go), *argv], cwd=work, env=env,
                            start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def page_limited_open(extra_pages: int) -> tuple[classmethod, list[int]]:
    """A ``TrialStore.open`` under which every store opened to write gets ``PRAGMA max_page_count``: the first its
    size + ``extra_pages``, the next ones the same (the disk stays as full). SQLite then refuses to grow it with
    SQLITE_FULL, "database or disk is full", as on a full disk. Also the list the limits set go to."""
    from autoinsert.trials.store import TrialStore

    real = TrialStore.open.__func__  # type: ignore[attr-defined]
    limits: list[int] = []

    def open_limited(cls, path, *, readonly=False, project_version=""):
        st = real(cls, path, readonly=readonly, project_version=project_version)
        if not readonly:
            pages = st._con.execute("PRAGMA page_count").fetchone()[0]
            limit = limits[0] if limits else pages + extra_pages
            limits.append(st._con.execute(f"PRAGMA max_page_count = {limit}").fetchone()[0])
        return st

    return classmethod(open_limited), limits
