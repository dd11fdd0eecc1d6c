"""The study's HTML report: one self-contained page (plotly embedded once, figures inlined, no
network), its tables sortable, and in a real browser (headless Chromium, which the test command
installs where it can: Debian's package `chromium`) its plots render with no console message."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mpcbench.study.parse import load_study
from mpcbench.study.report import write_report

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--virtual-time-budget=5000"]


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    """The committed smoke study's results, reported again in a copy."""
    out = tmp_path_factory.mktemp("smoke") / "smoke"
    shutil.copytree(ROOT / "results" / "smoke", out)
    write_report(out, load_study(out / "study.toml"))
    return out / "report.html"


def test_the_report_is_one_self_contained_page(report):
    text = report.read_text()
    assert text.count("<script") >= 3 and "<script src=" not in text  # nothing fetched
    assert "<link" not in text and text.count("Plotly.newPlot") == 2
    assert 'class="sortable"' in text and "rmse_x (m)" in text  # units in the heads
    assert "data:image/png;base64," in text  # the figures inlined
    assert "Provenance" in text and "Runs that did not complete" in text
    assert "smoke" in text.split("<h1>")[1]


def _chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found is None:
        pytest.skip("no Chromium here (make test installs Debian's chromium where it may)")
    return found


def test_in_a_browser_the_plots_render_without_a_console_message(report, tmp_path):
    chromium = _chromium()
    flags = [*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([chromium, *flags, "--enable-logging=stderr", "--v=0", "--dump-dom",
                          report.as_uri()], capture_output=True, text=True, timeout=180)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert dom.stdout.count('class="main-svg"') >= 4  # two plots drawn by plotly (2 svgs each)
    assert "<tbody><tr>" in dom.stdout
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line]
    assert not console, console
    shot = tmp_path / "report.png"
    done = subprocess.run([chromium, *flags, "--window-size=1400,2400", f"--screenshot={shot}",
                           report.as_uri()], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0 and shot.exists(), done.stderr[-2000:]
    from matplotlib.image import imread

    pixels = imread(shot)
    assert pixels.shape[0] >= 2000 and float(np.std(pixels)) > 0.05  # a page, not a blank
