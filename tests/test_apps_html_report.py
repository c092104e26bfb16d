"""``report.html``: the report's Markdown as one self-contained page, checked in a real headless Chromium."""

from __future__ import annotations

import base64
import html
import re
import shutil
import subprocess

import cv2
import numpy as np
import pytest

from evstereo.apps.html_report import ReportError, markdown_to_html, picture_note, write_html_report
from evstereo.viz import Panel, save_panels

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
NO_CHROMIUM = "no headless Chromium here (Debian: apt-get install chromium)"
# As the project's machines need them: no sandbox as root, no network, no first-run or sync work.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]


def report_folder(tmp_path):
    """A report folder with real pictures (drawn by evstereo.viz) and the Markdown that names them."""
    rng = np.random.default_rng(0)
    figures = tmp_path / "figures"
    disparity = rng.uniform(0, 40, (48, 64)).astype(np.float32)
    save_panels(
        figures / "panel_seq_000002.png",
        [
            Panel("predicted disparity", disparity, "magma", 0, 48, "px"),
            Panel("error", disparity / 10, "inferno"),
        ],
        columns=2,
    )
    save_panels(figures / "training_curve.png", [Panel("loss", rng.random((20, 30)), "gray")], columns=1)
    markdown = "\n".join(
        [
            "# evstereo demo",
            "",
            "Trained for **3.0 min** on `tiny` <data> & more",
            "on two lines.",
            "",
            "| Method | MAE | 1PE |",
            "|---|---|---|",
            "| EV-MGDispNet | 1.234 | 5.6 |",
            "| SGBM | 2.5 | 9.1 |",
            "",
            "## Training curve",
            "",
            "![training curve](figures/training_curve.png)",
            "",
            "![figures/panel_seq_000002.png](figures/panel_seq_000002.png)",
        ]
    )
    return markdown


def test_the_page_holds_the_tables_and_every_picture_inline_with_its_note(tmp_path):
    markdown = report_folder(tmp_path)
    page = markdown_to_html(markdown, tmp_path, "evstereo demo")
    assert page.startswith("<!DOCTYPE html>") and "<title>evstereo demo</title>" in page
    assert "<h1>evstereo demo</h1>" in page and "<h2>Training curve</h2>" in page
    assert (
        "<p>Trained for <strong>3.0 min</strong> on <code>tiny</code> &lt;data&gt; &amp; more on two lines.</p>"
        in page
    )
    assert "<th>Method</th><th>MAE</th><th>1PE</th>" in page
    assert "<td>EV-MGDispNet</td><td>1.234</td><td>5.6</td>" in page and page.count("<tr>") == 3
    inlined = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    files = [tmp_path / "figures" / n for n in ("training_curve.png", "panel_seq_000002.png")]
    assert [base64.b64decode(data) for data in inlined] == [path.read_bytes() for path in files]
    for source in ("figures/training_curve.png", "figures/panel_seq_000002.png"):
        assert html.escape(picture_note(source)) in page
    assert "http" not in page.replace('lang="en"', "")  # nothing to fetch


def test_a_missing_or_linked_picture_is_refused_naming_it_and_nothing_is_written(tmp_path):
    markdown = report_folder(tmp_path)
    (tmp_path / "figures" / "panel_seq_000002.png").unlink()
    with pytest.raises(ReportError, match=r"panel_seq_000002.png: the report's picture"):
        write_html_report(tmp_path / "report.html", markdown)
    outside = tmp_path.parent / f"{tmp_path.name}_outside.png"
    shutil.copy(tmp_path / "figures" / "training_curve.png", outside)
    (tmp_path / "figures" / "panel_seq_000002.png").symlink_to(outside)
    with pytest.raises(ReportError, match="is not a PNG or JPEG file here"):
        write_html_report(tmp_path / "report.html", markdown)
    assert not (tmp_path / "report.html").exists()


def chromium(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [CHROMIUM, *CHROMIUM_FLAGS, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason=NO_CHROMIUM)
def test_the_page_opens_in_headless_chromium_without_errors_every_image_decoded_not_blank(tmp_path):
    markdown = report_folder(tmp_path)
    page = write_html_report(tmp_path / "report.html", markdown, "evstereo demo")
    # A copy of the page with a script that counts the images the browser decoded (the report
    # itself has no script) and logs them; console errors show in Chromium's log on stderr.
    probe = tmp_path / "probe.html"
    counting = (
        "<script>window.addEventListener('load', () => { const all = [...document.images];"
        " const decoded = all.filter(i => i.complete && i.naturalWidth > 0);"
        " document.body.dataset.images = decoded.length + '/' + all.length; });</script></body>"
    )
    probe.write_text(page.read_text().replace("</body>", counting))
    profile = tmp_path / "profile"
    done = chromium(
        f"--user-data-dir={profile}",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=5000",
        "--dump-dom",
        probe.as_uri(),
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert 'data-images="2/2"' in done.stdout
    console = [line for line in done.stderr.splitlines() if "CONSOLE" in line]
    assert console == []
    shot = tmp_path / "shot.png"
    done = chromium(
        f"--user-data-dir={profile}", "--window-size=1000,1400", f"--screenshot={shot}", page.as_uri()
    )
    assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
    picture = cv2.imread(str(shot))
    assert picture.shape[:2] == (1400, 1000)
    not_white = np.any(picture < 200, axis=2).mean()
    assert 0.02 < not_white < 0.9 and len(np.unique(picture.reshape(-1, 3), axis=0)) > 50
