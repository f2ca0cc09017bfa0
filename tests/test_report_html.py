"""The HTML report, read back as a browser would: values and labels, embedded images, order, escaping, offline."""

from __future__ import annotations

import base64
import io
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import viewvote.report.html as report
from viewvote.errors import ImageDecodeError
from viewvote.report.html import ReportSection, build_html_report, image_data_uri, render_html, table_html


class Document(HTMLParser):
    """What a reader of the document gets: text per element, tables, images, links and every URL."""

    def __init__(self, text: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[str] = []
        self.texts: dict[str, list[str]] = {}
        self.tables: list[list[list[str]]] = []
        self.images: list[dict[str, str]] = []
        self.urls: list[str] = []
        self.ids: list[str] = []
        self._open: list[str] = []
        self._buffer: list[str] = []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        attributes = {k: v or "" for k, v in attrs}
        self.tags.append(tag)
        self.urls += [v for k, v in attributes.items() if k in ("src", "href")]
        if "id" in attributes:
            self.ids.append(attributes["id"])
        if tag == "img":
            self.images.append(attributes)
            return
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        self._open.append(tag)
        self._buffer = []

    def handle_endtag(self, tag: str) -> None:
        text = "".join(self._buffer)
        if tag in ("th", "td"):
            self.tables[-1][-1].append(text)
        self.texts.setdefault(tag, []).append(text)
        if self._open and self._open[-1] == tag:
            self._open.pop()
        self._buffer = []

    def handle_data(self, data: str) -> None:
        self._buffer.append(data)


def png(height: int, width: int, seed: int = 0) -> bytes:
    image = np.random.default_rng(seed).integers(0, 255, (height, width, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def decoded(uri: str) -> Image.Image:
    head, data = uri.split(",", 1)
    assert head == "data:image/png;base64"
    return Image.open(io.BytesIO(base64.b64decode(data)))


@pytest.fixture()
def figure_file(tmp_path: Path) -> Path:
    path = tmp_path / "figure.png"
    path.write_bytes(png(24, 32))
    return path


ROWS = [
    {"network": "efficientnet_lite0", "top1": 0.8571428, "n": np.int64(42)},
    {"network": "lite1 <b>bold</b>", "top1": np.float32(0.5), "ci": None},
]


def sections(figure_file: Path) -> list[ReportSection]:
    return [
        ReportSection(
            "Accuracy & agreement",
            text="Top-1 over 42 models.\n\nSecond <paragraph>.",
            rows=ROWS,
            images=[("confusion <script>alert(1)</script>", figure_file)],
        ),
        ReportSection("Views", images=[('polar "rings"', png(10, 20, 1)), ("wide", png(5, 40, 2))]),
        ReportSection("Notes", text="nothing else"),
    ]


def test_sections_appear_in_order_with_a_table_of_contents(tmp_path: Path, figure_file: Path) -> None:
    doc = Document(build_html_report(sections(figure_file), tmp_path / "r.html", title="Eval <1>").read_text("utf-8"))
    assert doc.texts["title"] == ["Eval <1>"] and doc.texts["h1"] == ["Eval <1>"]
    assert doc.texts["h2"] == ["Accuracy & agreement", "Views", "Notes"]
    assert doc.ids == ["section-1", "section-2", "section-3"]
    assert doc.texts["a"] == doc.texts["h2"]  # the contents list, in the same order ...
    assert [u for u in doc.urls if u.startswith("#")] == ["#section-1", "#section-2", "#section-3"]  # ... linking them


def test_the_table_holds_the_values_and_labels(figure_file: Path) -> None:
    doc = Document(render_html(sections(figure_file)))
    (table,) = doc.tables
    assert table == [
        ["network", "top1", "n", "ci"],
        ["efficientnet_lite0", "0.8571", "42", ""],
        ["lite1 <b>bold</b>", "0.5", "", ""],
    ]
    assert "b" not in doc.tags  # the label is text, not markup
    assert doc.texts["p"][1:] == ["Top-1 over 42 models.", "Second <paragraph>.", "nothing else"]  # after the meta line


def test_text_is_escaped_not_interpreted(figure_file: Path) -> None:
    doc = Document(render_html(sections(figure_file), title="<script>x</script>"))
    assert "script" not in doc.tags
    assert doc.texts["title"] == ["<script>x</script>"]
    assert doc.texts["figcaption"] == ["confusion <script>alert(1)</script>", 'polar "rings"', "wide"]
    assert [i["alt"] for i in doc.images] == doc.texts["figcaption"]


def test_images_are_embedded_pngs_of_their_size(figure_file: Path) -> None:
    doc = Document(render_html(sections(figure_file)))
    sizes = [decoded(i["src"]).size for i in doc.images]
    assert sizes == [(32, 24), (20, 10), (40, 5)]  # (width, height), in section order
    assert base64.b64decode(doc.images[0]["src"].split(",", 1)[1]) == figure_file.read_bytes()  # exactly the file


def test_the_document_is_self_contained(figure_file: Path) -> None:
    text = render_html(sections(figure_file))
    doc = Document(text)
    assert all(u.startswith(("data:image/png;base64,", "#")) for u in doc.urls)
    assert "http://" not in text and "https://" not in text and "url(" not in text and "@import" not in text
    assert not {"link", "script", "iframe", "object"} & set(doc.tags)
    assert doc.texts["style"][0].strip()  # the styling travels inside the file


def test_one_section_has_no_table_of_contents() -> None:
    doc = Document(render_html([ReportSection("Only")]))
    assert "nav" not in doc.tags and doc.texts["h2"] == ["Only"]


def test_table_html() -> None:
    rows = [{"a": 1, "b": 0.123456, "c": "x<y"}, {"b": float("nan"), "d": True}]
    (table,) = Document(table_html(rows)).tables
    assert table == [["a", "b", "c", "d"], ["1", "0.1235", "x<y", ""], ["", "NaN", "", "True"]]
    assert table_html(rows).count('class="num"') == 3  # numbers, not booleans or text, are right-aligned
    assert table_html([]) == ""
    assert Document(table_html([{"b": 0.123456}], float_format="{:.2f}")).tables == [[["b"], ["0.12"]]]


def test_written_atomically(tmp_path: Path, figure_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = report.write_bytes_atomic

    def spy(path, data):
        calls.append(Path(path))
        real(path, data)

    monkeypatch.setattr(report, "write_bytes_atomic", spy)
    out = tmp_path / "site" / "report.html"
    assert build_html_report(sections(figure_file), out) == out
    assert calls == [out]
    assert sorted(p.name for p in out.parent.iterdir()) == ["report.html"]
    assert out.read_text("utf-8").startswith("<!DOCTYPE html>")


def test_bad_image_keeps_previous_report(tmp_path: Path, figure_file: Path) -> None:
    out = tmp_path / "report.html"
    build_html_report(sections(figure_file), out)
    before = out.read_bytes()
    not_png = tmp_path / "notes.txt"
    not_png.write_text("hello")
    with pytest.raises(ImageDecodeError, match=r"notes\.txt: not a PNG, JPEG or GIF image"):
        build_html_report([ReportSection("x", images=[("c", not_png)])], out)
    with pytest.raises(ImageDecodeError, match=r"missing\.png: cannot read the image"):
        build_html_report([ReportSection("x", images=[("c", tmp_path / "missing.png")])], out)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix not in {".png", ".txt"}) == ["report.html"]


def test_matplotlib_figure_is_embedded() -> None:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(2, 1), dpi=50)
    figure.add_subplot().plot([0, 1], [1, 0])
    image = decoded(image_data_uri(figure))
    assert image.format == "PNG" and image.size[0] > image.size[1] > 20  # a 2:1 figure at 50 dpi, cut to its content
    doc = Document(render_html([ReportSection("Plot", images=[("curve", figure)])]))
    assert decoded(doc.images[0]["src"]).size == image.size
