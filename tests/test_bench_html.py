"""``report.html``: self-contained, and it renders in a headless browser (Debian's Chromium)."""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from test_bench_headline import synthetic  # tests/ is on sys.path (pytest's prepend mode)

from train.bench.report import write_outputs

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="no headless browser: Debian's chromium is not installed "
    "(apt-get install -y chromium; .ci/run installs it)",
)

#: Appended to a copy of the page: after load, how many of its images the browser decoded.
PROBE = (
    '<img alt="control" src="data:image/png;base64,AAAA">'  # not a PNG: must not decode
    '<script>window.addEventListener("load", () => { const im = [...document.images]; '
    'const d = document.createElement("div"); d.id = "decoded"; d.textContent = '
    'im.filter(i => i.complete && i.naturalWidth > 0).length + " of " + im.length; '
    "document.body.appendChild(d); });</script></body>"
)


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, dict[str, Path]]:
    # without families: no rliable aggregates (tested in test_aggregates), three figures
    out = tmp_path_factory.mktemp("bench")
    return out, write_outputs(synthetic(families=()), out)


def chromium(args: list[str], profile: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         f"--user-data-dir={profile}", *args],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_report_html_embeds_every_figure_and_needs_no_other_file(written):
    out, paths = written
    page = (out / "report.html").read_text()
    assert paths["html"] == out / "report.html"
    refs = re.findall(r'(?:src|href)="([^"]*)"', page)
    images = re.findall(r'<img alt="([^"]*)" src="data:image/png;base64,([^"]+)"', page)
    pngs = sorted(p.name for p in paths.values() if p.suffix == ".png")
    assert len(pngs) == 3 and len(refs) == len(images) == len(pngs)
    for alt, data in images:  # each embedded figure is the PNG the bench wrote, byte for byte
        assert base64.b64decode(data) == (out / f"{alt}.png").read_bytes()
    assert not re.search(r"https?://|<script|<link|@import", page)
    # the headline table opens the page, before the full tables
    first_table = page.index("<table>")
    assert page.index("<th>safe?</th>") > first_table
    assert page.index("<th>safe?</th>") < page.index("<th>‖WuT‖∞</th>")
    assert "<td>✗ breaks sampled (24b)</td>" in page


@needs_chromium
def test_report_html_renders_in_headless_chromium(written, tmp_path):
    out, _ = written
    probe = tmp_path / "probe.html"
    probe.write_text((out / "report.html").read_text().replace("</body>", PROBE))
    dom = chromium(["--dump-dom", "--virtual-time-budget=10000", probe.as_uri()], tmp_path / "p")
    assert dom.returncode == 0, dom.stderr[-2000:]
    # the browser decoded the three figures and refused the control
    assert 'id="decoded">3 of 4<' in dom.stdout
    headers = re.findall(r"<th>([^<]*)</th>", dom.stdout)
    assert headers[:2] == ["agent", "kind"] and "safe?" in headers
    assert "<td>two-dof:im ★</td>" in dom.stdout

    shot = tmp_path / "page.png"
    run = chromium(
        [f"--screenshot={shot}", "--window-size=1280,1400", (out / "report.html").as_uri()],
        tmp_path / "s",
    )
    assert run.returncode == 0 and shot.stat().st_size > 10_000, run.stderr[-2000:]
    from matplotlib.image import imread

    img = imread(shot)[..., :3]
    ink = (img.min(axis=2) < 0.5).mean()  # dark pixels: text, table rules, figures
    assert 0.01 < ink < 0.6 and img.std() > 0.05
