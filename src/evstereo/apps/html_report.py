"""``report.html``: a report's Markdown as one self-contained web page, pictures inline.

The demo and ``evaluate`` write their report as Markdown (``report.md``); :func:`markdown_to_html`
turns the part of Markdown they use (headings, paragraphs, pipe tables, images, ``**bold**``,
```code```) into HTML, every ``![alt](figures/x.png)`` read from the report's folder and inlined as a
``data:`` URI, so the one file opens in any browser, sent or moved alone. Under each picture whose
name :data:`PICTURE_NOTES` knows, a short note says how to read it. Nothing is fetched: no script,
no style sheet, no font from elsewhere.
"""

from __future__ import annotations

import base64
import html
import os
import re
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_write_text

#: How to read each kind of picture, by the start of its file name.
PICTURE_NOTES = {
    "training_curve": (
        "Left: the training loss per step (log scale), the total and the full-resolution smooth-L1 "
        "part; it should fall fast, then flatten. Right: the learning rate (warm-up, then cosine)."
    ),
    "panel_": (
        "One test frame, as in the paper's Fig. 4: the left events (newest per pixel, ON red, OFF "
        "blue), the edge-aware event frame E_EAA, the motion confidence map, the predicted disparity "
        "and the ground truth on one colour scale (bright = near), and the absolute error "
        "(dark = right; black where there is no ground truth)."
    ),
    "network_input": (
        "What the network sees of the left camera: four channels of the mixed-density event stack "
        "(channel l holds the newest N_e/2^l events: red ON, blue OFF), the motion confidence map "
        "(bright = recent events) and E_EAA, the events weighted by the EAA module."
    ),
    "figures/": (
        "One evaluated frame, as in the paper's Fig. 4: events, E_EAA, motion map, predicted "
        "disparity, ground truth (bright = near) and absolute error (black: no ground truth)."
    ),
}
IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}
#: The largest picture inlined (bytes); a larger one is refused, naming it.
MAX_PICTURE_BYTES = 32 * 1024 * 1024

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em;
       color: #1a1a1a; line-height: 1.45; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.92em; }
th, td { border: 1px solid #c8c8c8; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
th { background: #f0f0f0; }
figure { margin: 1em 0; }
img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #444; max-width: 60em; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""


class ReportError(EvstereoError, ValueError):
    """A picture the report names that cannot be inlined."""


_IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)\s]+)\)$")


def _inline(text: str) -> str:
    """Escaped text with ``**bold**`` and ```code``` marked up."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if len(part) >= 2 and part.startswith("`") and part.endswith("`"):
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
        else:
            escaped = html.escape(part)
            out.append(re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", escaped))
    return "".join(out)


def _cells(row: str) -> list[str]:
    return [cell.strip() for cell in row.strip().strip("|").split("|")]


def _table(rows: list[str]) -> str:
    header, body = _cells(rows[0]), [_cells(r) for r in rows[2:]]
    lines = ["<table>", "<thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in header) + "</tr></thead>"]
    lines.append("<tbody>")
    lines += ["<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>" for row in body]
    lines.append("</tbody></table>")
    return "\n".join(lines)


def picture_note(source: str) -> str | None:
    """The note of :data:`PICTURE_NOTES` for the picture at ``source``, or None."""
    name = Path(source).name
    for start, note in PICTURE_NOTES.items():
        if name.startswith(start) or (start.endswith("/") and source.startswith(start)):
            return note
    return None


def _figure(alt: str, source: str, folder: Path) -> str:
    path = folder / source
    kind = IMAGE_TYPES.get(path.suffix.lower())
    if kind is None or not path.is_file() or path.is_symlink():
        raise ReportError(f"{path}: the report's picture {source!r} is not a PNG or JPEG file here")
    size = path.stat().st_size
    if size > MAX_PICTURE_BYTES:
        raise ReportError(f"{path}: {size:,} bytes, more than the {MAX_PICTURE_BYTES:,} a report inlines")
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    note = picture_note(source)
    caption = f"<figcaption>{html.escape(note)}</figcaption>" if note else ""
    return f'<figure><img alt="{html.escape(alt)}" src="data:{kind};base64,{data}">{caption}</figure>'


def markdown_to_html(markdown: str, folder: str | os.PathLike, title: str = "evstereo report") -> str:
    """The page of ``markdown``, pictures read from ``folder`` (see the module doc).

    Raises:
        ReportError: a picture that is missing, a link, not PNG / JPEG or too large.
    """
    folder = Path(folder)
    blocks: list[str] = []
    paragraph: list[str] = []
    lines = markdown.splitlines()

    def end_paragraph() -> None:
        if paragraph:
            blocks.append(f"<p>{_inline(' '.join(paragraph))}</p>")
            paragraph.clear()

    index = 0
    while index < len(lines):
        line = lines[index].strip()
        image = _IMAGE.match(line)
        if not line:
            end_paragraph()
        elif line.startswith("#"):
            end_paragraph()
            level = min(len(line) - len(line.lstrip("#")), 6)
            blocks.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif image:
            end_paragraph()
            blocks.append(_figure(image["alt"], image["src"], folder))
        elif line.startswith("|") and index + 1 < len(lines) and lines[index + 1].strip().startswith("|---"):
            end_paragraph()
            rows = []
            while index < len(lines) and lines[index].strip().startswith("|"):
                rows.append(lines[index])
                index += 1
            blocks.append(_table(rows))
            continue
        else:
            paragraph.append(line)
        index += 1
    end_paragraph()
    body = "\n".join(blocks)
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{STYLE}</style></head>\n<body>\n{body}\n</body></html>\n"
    )


def write_html_report(path: str | os.PathLike, markdown: str, title: str = "evstereo report") -> Path:
    """Write ``markdown`` as the self-contained page ``path`` (pictures from its folder), atomically."""
    path = Path(path)
    return atomic_write_text(path, markdown_to_html(markdown, path.parent, title))
