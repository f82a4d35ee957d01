"""The replay page: self-contained, loads in headless Chromium without errors, shows the tree and the plots."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from review_helpers import cut

from autoinsert.review.replay import line_of_action_contact, replay_data, write_replay
from autoinsert.review.trace import geometry_of, read_trace

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian package `chromium`; "
                                                              "`make test` installs it via `make system-tools`)")


def test_page_is_self_contained(short_trace, tmp_path: Path) -> None:
    page, _ = write_replay(short_trace[0], tmp_path / "replay.html")
    html = page.read_text()
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", html, re.I)
    assert not re.search(r"@import|url\(\s*['\"]?https?:", html, re.I)
    assert "default-src 'none'" in html  # the page may not fetch anything
    assert '<script id="trace-data" type="application/json">' in html
    assert html.count("<script") == 2 and "<link" not in html


def test_page_data(short_trace) -> None:
    tr = read_trace(short_trace[0])
    d = replay_data(tr)
    n = len(tr.ticks)
    assert d["n"] == n and len(d["t"]) == n and all(len(c) == n for c in d["w"])
    assert len(d["truth"]) == len(d["believed"]) == 6 * n and len(d["cp"]) == len(d["cf"]) == 3 * n
    assert d["status"][0] == [0, tr.ticks[0]["status"]]
    assert any(v is not None for v in d["cp"]), "no contact point in a run that touches the floor"
    assert d["error"] is None


def test_line_of_action_contact_finds_the_corner() -> None:
    from autoinsert.fixture import ReceptacleGeometry

    geo = geometry_of(ReceptacleGeometry())
    plate = ReceptacleGeometry().plate
    corner = np.array([-plate.width_m / 2, -plate.length_m / 2, 0.0])  # the lower (-x, -y) corner, plate frame
    F = np.array([3.0, 2.0, 40.0])  # the floor pushes up (and a little sideways)
    r_tool = corner - np.asarray(plate.tool_origin_in_plate())
    w = np.concatenate([F, np.cross(r_tool, F)])
    point, force = line_of_action_contact(w, geo)
    assert np.allclose(point, corner, atol=2e-3) and np.allclose(force, F)
    assert line_of_action_contact(np.array([1.0, 0, 0, 0, 0, 0]), geo) is None  # below the noise


def test_broken_trace_page_says_where(trace_copy: Path, tmp_path: Path) -> None:
    cut(trace_copy, 150, b'{"k":149,')
    page, tr = write_replay(trace_copy, tmp_path / "broken.html")
    assert tr.error is not None and len(tr.ticks) == 149
    html = page.read_text()
    assert "line 151" in html and "the 149 ticks before it" in html


def _chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
           "--virtual-time-budget=5000", "--window-size=1400,900", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _console_errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "CONSOLE" in ln and re.search(r"Uncaught|Error", ln)]


@needs_chromium
def test_chromium_loads_without_errors_and_shows_tree_and_plots(short_trace, tmp_path: Path) -> None:
    page, tr = write_replay(short_trace[0], tmp_path / "replay.html")
    dom = _chromium(tmp_path, "--dump-dom", page.as_uri())
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'data-replay="ready"' in dom.stdout, "the page script did not finish: " + dom.stdout[-800:]
    assert '<div id="errors"></div>' in dom.stdout, "the page reported an error"
    assert not _console_errors(dom.stderr), _console_errors(dom.stderr)
    assert 'id="node-0"' in dom.stdout and "st-R" in dom.stdout  # the tree, coloured
    shot = tmp_path / "replay.png"
    run = _chromium(tmp_path, f"--screenshot={shot}", page.as_uri())
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    assert not _console_errors(run.stderr), _console_errors(run.stderr)
    import matplotlib.image as mpimg

    img = mpimg.imread(shot)[..., :3]
    assert img.shape[0] >= 800 and img.shape[1] >= 1300
    assert img.std() > 0.05, "blank screenshot"
    tree = img[100:700, 15:340]
    plots = img[100:840, 370:830]
    assert tree.std() > 0.03 and plots.std() > 0.03

    def has(region: np.ndarray, rgb: tuple[int, int, int], tol: float = 0.06) -> bool:
        return bool(np.any(np.all(np.abs(region - np.array(rgb) / 255.0) < tol, axis=-1)))

    assert has(tree, (0xf2, 0xb7, 0x05)), "no running node coloured in the tree"
    assert has(plots, (0xd6, 0x27, 0x28)) and has(plots, (0x1f, 0x77, 0xb4)), "no force curves in the plots"
    keep = os.environ.get("AUTOINSERT_REVIEW_SHOTS")
    if keep:  # a folder to look at the screenshot in; not needed for the test
        shutil.copy(shot, Path(keep) / "replay.png")


@needs_chromium
def test_chromium_shows_the_break_of_a_broken_trace(trace_copy: Path, tmp_path: Path) -> None:
    cut(trace_copy, 150, b'{"k":149,')
    page, _ = write_replay(trace_copy, tmp_path / "broken.html")
    dom = _chromium(tmp_path, "--dump-dom", page.as_uri())
    assert 'data-replay="ready"' in dom.stdout
    banner = re.search(r'<div id="banner"[^>]*class="show"[^>]*>(.*?)</div>', dom.stdout, re.S)
    assert banner and "line 151" in banner.group(1) and "149 ticks" in banner.group(1)
    assert not _console_errors(dom.stderr)


def test_a_perception_estimate_is_drawn_rather_than_the_line_of_action(trace_copy: Path) -> None:
    import json

    lines = trace_copy.read_text().splitlines()
    est = {"kind": "point", "p": [-0.19, -0.5, 0.0], "F": [0.0, 0.0, 30.0], "face": "tube_yneg-z"}
    d = json.loads(lines[100])
    d["c"] = est  # line 101 is tick 99: from there on, until the next change
    lines[100] = json.dumps(d)
    d = json.loads(lines[120])
    d["c"] = None
    lines[120] = json.dumps(d)
    trace_copy.write_text("\n".join(lines) + "\n")
    tr = read_trace(trace_copy)
    assert tr.ticks[99]["c"] == est and tr.ticks[118]["c"] == est and tr.ticks[119]["c"] is None
    data = replay_data(tr)
    assert data["cp"][3 * 99: 3 * 99 + 3] == est["p"] and data["cf"][3 * 110: 3 * 110 + 3] == est["F"]
    src = dict((i, s) for i, s in data["csrc"])
    assert src[99] == "perception estimate"
    assert all(s != "perception estimate" for i, s in data["csrc"] if i >= 119)
