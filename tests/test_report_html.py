"""report.html reads from its folder: figures linked from figures/ (each PNG stored once), alt
text, notes, and it renders.

The rendering test opens the file in headless Chromium (Debian's ``chromium``); it is skipped
with a reason when the browser is not installed (``.ci/run`` installs it).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from assistme_study.errors import IncompleteBlocksWarning
from assistme_study.report import build_report

DATA = Path(__file__).parents[1] / "data"
CHROMIUM = shutil.which("chromium") or (
    "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None)
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--hide-scrollbars", "--mute-audio"]


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("html")
    src = tmp / "study.csv"
    lines = (DATA / "paper_trials_long.csv").read_text().splitlines()
    src.write_text("\n".join(line for line in lines if line != "4,RB,172,1") + "\n")
    assert len(src.read_text().splitlines()) == len(lines) - 1  # one incomplete block
    with pytest.warns(IncompleteBlocksWarning):
        build_report([str(src)], str(tmp / "r"), metrics=("score", "collisions"))
    return tmp / "r"


def test_html_links_the_figures_of_its_folder_with_alt_text(page):
    text = (page / "report.html").read_text(encoding="utf-8")
    imgs = re.findall(r"<img\b[^>]*>", text)
    assert len(imgs) == 2                                 # one box plot per metric
    md = (page / "report.md").read_text(encoding="utf-8")
    for tag in imgs:
        src = re.search(r'src="([^"]+)"', tag).group(1)
        assert re.fullmatch(r"figures/[a-z_]+\.png", src), src
        assert (page / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({src})" in md                          # the same file as the Markdown's
        alt = re.search(r'alt="([^"]+)"', tag)
        assert alt and len(alt.group(1)) > 20
    assert "base64" not in text                           # stored once, not embedded
    # nothing to fetch from outside the folder
    assert not re.search(r'(src|href)="(?!figures/)[^"#]', text)


def test_html_carries_the_notes_and_readable_headings(page):
    text = (page / "report.html").read_text(encoding="utf-8")
    md = (page / "report.md").read_text(encoding="utf-8")
    notes = md.split("## Notes")[1].split("\n## ")[0]
    for line in notes.strip().splitlines():
        note = line.removeprefix("- ")
        import html

        assert html.escape(note) in text, note
    for quoted in re.findall(r"^> (.+)$", md, flags=re.M):   # per-table notes
        assert html.escape(quoted) in text
    headings = re.findall(r"<h[1-4]>([^<]+)</h[1-4]>", text)
    assert not [h for h in headings if re.fullmatch(r"[a-z]+(_[a-z]+)+", h)], headings


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium (Debian package 'chromium') "
                                             "is not installed; .ci/run installs it")
def test_html_renders_in_chromium_and_every_image_loads(page, tmp_path):
    html_file = page / "report.html"
    probe = page / "probe.html"   # beside report.html: the figures are linked from its folder
    # every image must load and decode completely: drawn on a canvas, its last pixel row is
    # opaque (the figures have an opaque background; a truncated file leaves it transparent)
    script = ("<script>window.addEventListener('load', () => {"
              "const imgs = [...document.images]; let ok = 0;"
              "for (const i of imgs) { if (!(i.complete && i.naturalWidth > 0)) continue;"
              "const c = document.createElement('canvas'); c.width = i.naturalWidth;"
              "c.height = i.naturalHeight; const g = c.getContext('2d'); g.drawImage(i, 0, 0);"
              "const row = g.getImageData(0, c.height - 1, c.width, 1).data;"
              "let opaque = true; for (let k = 3; k < row.length; k += 4) "
              "if (row[k] !== 255) { opaque = false; break; } if (opaque) ok++; }"
              "const small = imgs.filter(i => i.getBoundingClientRect().width < 400);"
              "document.body.setAttribute('data-probe', imgs.length + '/' + ok + '/' + "
              "small.length);});</script>")
    probe.write_text(html_file.read_text(encoding="utf-8").replace("</body>",
                                                                   script + "</body>"),
                     encoding="utf-8")
    common = [CHROMIUM, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
              "--allow-file-access-from-files",   # a canvas may read the folder's images
              "--window-size=1280,2400", "--virtual-time-budget=5000"]
    dom = subprocess.run([*common, "--dump-dom", probe.as_uri()], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    m = re.search(r'data-probe="(\d+)/(\d+)/(\d+)"', dom)
    assert m, dom[-500:]
    total, loaded, small = map(int, m.groups())
    assert total == 2 and loaded == total and small == 0
    shot = tmp_path / "shot.png"
    subprocess.run([*common, f"--screenshot={shot}", html_file.as_uri()],
                   capture_output=True, timeout=120, check=True)
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
