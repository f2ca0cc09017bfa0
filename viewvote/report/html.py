"""A self-contained HTML report: one file, inline CSS, every image embedded, works offline.

::

    sections = [ReportSection("Accuracy", text="Top-1 over 42 models.", rows=table_rows,
                              images=[("Confusion matrix", "confusion.png")])]
    build_html_report(sections, "report.html", title="viewvote evaluation")

All text (titles, paragraphs, captions, table cells) is HTML-escaped; images become
``data:`` URIs; the file is written atomically, so a reader never sees half a report.
"""

from __future__ import annotations

import base64
import html
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from numbers import Integral, Real
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from .._files import write_bytes_atomic
from ..errors import ImageDecodeError

_MAGIC = (
    (b"\x89PNG\r\n\x1a\n", "image/png"),
    (b"\xff\xd8\xff", "image/jpeg"),
    (b"GIF87a", "image/gif"),
    (b"GIF89a", "image/gif"),
)

_CSS = """
:root { color-scheme: light; }
* { box-sizing: border-box; }
body { margin: 0; background: #f6f7f9; color: #1d2330; line-height: 1.5;
       font: 15px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif; }
main { max-width: 1100px; margin: 0 auto; padding: 2rem 1.5rem 3rem; }
h1 { font-size: 1.8rem; margin: 0 0 .25rem; }
h2 { font-size: 1.3rem; margin: 0 0 .75rem; padding-bottom: .3rem; border-bottom: 1px solid #e1e4ea; }
.meta { color: #667085; font-size: .85rem; margin: 0 0 1.5rem; }
nav ol { margin: 0 0 1.5rem; padding-left: 1.4rem; }
nav a, nav a:visited { color: #2453a6; text-decoration: none; }
section { background: #fff; border: 1px solid #e1e4ea; border-radius: 8px; padding: 1.25rem 1.5rem;
          margin: 0 0 1.5rem; }
p { margin: 0 0 .75rem; white-space: pre-line; }
.table-wrap { overflow-x: auto; margin: 0 0 1rem; }
table { border-collapse: collapse; font-size: .9rem; min-width: 40%; }
th, td { padding: .35rem .7rem; border-bottom: 1px solid #e1e4ea; text-align: left; vertical-align: top; }
th { background: #eef1f6; font-weight: 600; position: sticky; top: 0; }
tbody tr:nth-child(even) { background: #f8f9fb; }
tbody tr:hover { background: #eef3fc; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.figures { display: flex; flex-wrap: wrap; gap: 1rem; }
figure { margin: 0; flex: 1 1 320px; max-width: 100%; }
figure img { max-width: 100%; height: auto; border: 1px solid #e1e4ea; border-radius: 4px; background: #fff; }
figcaption { color: #475467; font-size: .85rem; margin-top: .3rem; }
footer { color: #98a2b3; font-size: .8rem; text-align: center; }
"""


@runtime_checkable
class _Figure(Protocol):
    """Anything with matplotlib's ``savefig(file, format=...)``."""

    def savefig(self, fname: Any, *args: Any, **kwargs: Any) -> Any: ...


ImageSource = str | os.PathLike[str] | bytes | _Figure
"""A PNG/JPEG/GIF file path, its bytes, or a matplotlib figure (saved as PNG)."""


@dataclass
class ReportSection:
    """One section of the report.

    Attributes
    ----------
    title : str
    text : str
        Plain text shown above the table; blank lines separate paragraphs.
    rows : list of dict
        A table (see :func:`table_html`); empty for none.
    images : list of (caption, image)
        ``image`` is a file path, PNG/JPEG/GIF bytes, or a matplotlib figure.
    """

    title: str
    text: str = ""
    rows: Sequence[Mapping[str, Any]] = field(default_factory=list)
    images: Sequence[tuple[str, ImageSource]] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# Pieces


def _esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _is_number(value: object) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def format_cell(value: object, float_format: str = "{:.4g}") -> str:
    """Text of one table cell: ``None`` -> empty, floats via ``float_format``, else ``str``."""
    if value is None:
        return ""
    if isinstance(value, Integral) and not isinstance(value, bool):
        return str(int(value))
    if _is_number(value):
        number = float(value)  # type: ignore[arg-type]
        return "NaN" if math.isnan(number) else float_format.format(number)
    return str(value)


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Union of the rows' keys, in order of first appearance."""
    return list(dict.fromkeys(key for row in rows for key in row))


def table_html(rows: Sequence[Mapping[str, Any]], float_format: str = "{:.4g}") -> str:
    """An HTML ``<table>`` of ``rows`` (columns: every key, in order of first appearance).

    Missing cells are empty, numbers are right-aligned, everything is escaped. Returns ``""``
    for no rows.
    """
    if not rows:
        return ""
    columns = _columns(rows)
    head = "".join(f"<th>{_esc(c)}</th>" for c in columns)
    body = []
    for row in rows:
        cells = []
        for c in columns:
            value = row.get(c)
            cls = ' class="num"' if _is_number(value) else ""
            cells.append(f"<td{cls}>{_esc(format_cell(value, float_format))}</td>")
        body.append(f"<tr>{''.join(cells)}</tr>")
    return (
        f'<div class="table-wrap"><table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n'
        + "\n".join(body)
        + "\n</tbody></table></div>"
    )


def _image_bytes(image: ImageSource) -> tuple[bytes, str]:
    """The bytes of ``image`` and a name for error messages."""
    if isinstance(image, bytes | bytearray | memoryview):
        return bytes(image), "image bytes"
    if isinstance(image, str | os.PathLike):
        path = Path(image)
        try:
            return path.read_bytes(), str(path)
        except OSError as exc:
            raise ImageDecodeError(f"{path}: cannot read the image ({exc.strerror or exc})") from exc
    if isinstance(image, _Figure):
        buffer = io.BytesIO()
        image.savefig(buffer, format="png", bbox_inches="tight")
        return buffer.getvalue(), "figure"
    raise ImageDecodeError(f"cannot embed a {type(image).__name__}: pass a PNG/JPEG/GIF path, bytes or a figure")


def image_data_uri(image: ImageSource) -> str:
    """``data:image/...;base64,...`` of a PNG, JPEG or GIF (path, bytes or matplotlib figure)."""
    data, name = _image_bytes(image)
    mime = next((m for magic, m in _MAGIC if data.startswith(magic)), None)
    if mime is None:
        raise ImageDecodeError(f"{name}: not a PNG, JPEG or GIF image")
    return f"data:{mime};base64,{base64.b64encode(data).decode('ascii')}"


def _figures_html(images: Sequence[tuple[str, ImageSource]]) -> str:
    if not images:
        return ""
    figures = [
        f'<figure><img src="{image_data_uri(image)}" alt="{_esc(caption)}"><figcaption>{_esc(caption)}</figcaption></figure>'
        for caption, image in images
    ]
    return '<div class="figures">\n' + "\n".join(figures) + "\n</div>"


def _paragraphs(text: str) -> str:
    blocks = [b.strip() for b in text.replace("\r\n", "\n").split("\n\n")]
    return "\n".join(f"<p>{_esc(b)}</p>" for b in blocks if b)


def section_html(section: ReportSection, anchor: str, float_format: str = "{:.4g}") -> str:
    """One ``<section>`` with ``id=anchor``: heading, text, table, figures."""
    parts = [
        f"<h2>{_esc(section.title)}</h2>",
        _paragraphs(section.text),
        table_html(section.rows, float_format),
        _figures_html(section.images),
    ]
    return f'<section id="{_esc(anchor)}">\n' + "\n".join(p for p in parts if p) + "\n</section>"


def _toc_html(sections: Sequence[ReportSection]) -> str:
    if len(sections) < 2:
        return ""
    items = "".join(f'<li><a href="#section-{i}">{_esc(s.title)}</a></li>' for i, s in enumerate(sections, 1))
    return f"<nav><ol>{items}</ol></nav>"


def _generator() -> str:
    try:
        return f"viewvote {version('viewvote')}"
    except PackageNotFoundError:  # not installed: still write the report
        return "viewvote"


# ---------------------------------------------------------------------------------------------
# The report


def render_html(
    sections: Sequence[ReportSection], title: str = "viewvote report", *, float_format: str = "{:.4g}", created: str | None = None
) -> str:
    """The complete HTML document (see :func:`build_html_report`)."""
    created = created or datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    body = "\n".join(section_html(s, f"section-{i}", float_format) for i, s in enumerate(sections, 1))
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_esc(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<main>
<h1>{_esc(title)}</h1>
<p class="meta">Generated {_esc(created)} by {_esc(_generator())}</p>
{_toc_html(sections)}
{body}
<footer>{_esc(title)}</footer>
</main>
</body>
</html>
"""


def build_html_report(
    sections: Sequence[ReportSection],
    out_path: str | os.PathLike[str],
    title: str = "viewvote report",
    *,
    float_format: str = "{:.4g}",
) -> Path:
    """Write a self-contained HTML report.

    Parameters
    ----------
    sections : sequence of ReportSection
    out_path : path
        The ``.html`` file; its folder is created. Written atomically.
    title : str
    float_format : str
        ``str.format`` pattern for float table cells.

    Returns
    -------
    Path
        ``out_path``.

    Raises
    ------
    ImageDecodeError
        If an image cannot be read or is not PNG, JPEG or GIF (nothing is written then).
    """
    document = render_html(sections, title, float_format=float_format).encode("utf-8")
    out = Path(out_path)
    write_bytes_atomic(out, document)
    return out
