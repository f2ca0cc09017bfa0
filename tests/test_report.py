"""The HTML report: one offline file, escaped text, embedded images, atomic write."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import viewvote.report.html as report
from viewvote.errors import ImageDecodeError
from viewvote.report.html import ReportSection, build_html_report, image_data_uri, table_html

DATA_URI = re.compile(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"')


@pytest.fixture()
def pngs(tmp_path: Path) -> list[Path]:
    rng = np.random.default_rng(0)
    paths = []
    for i in range(2):
        paths.append(tmp_path / f"figure{i}.png")
        Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(paths[-1])
    return paths


def sections(pngs: list[Path]) -> list[ReportSection]:
    rows = [{"network": "efficientnet_lite0", "top1": 0.8571428, "n": np.int64(42)},
            {"network": "lite1 <b>", "top1": np.float32(0.5), "ci": None}]
    return [ReportSection("Accuracy & agreement", text="Top-1 over 42 models.\n\nSecond <paragraph>.", rows=rows,
                          images=[("confusion <script>alert(1)</script>", pngs[0])]),
            ReportSection("Views", images=[("polar \"rings\"", pngs[1].read_bytes())])]


def test_report_content(tmp_path: Path, pngs: list[Path]) -> None:
    out = build_html_report(sections(pngs), tmp_path / "out" / "report.html", title="Eval <1>")
    assert out == tmp_path / "out" / "report.html"
    text = out.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert "<title>Eval &lt;1&gt;</title>" in text and "<h1>Eval &lt;1&gt;</h1>" in text
    assert "<h2>Accuracy &amp; agreement</h2>" in text and "<h2>Views</h2>" in text
    assert '<a href="#section-1">Accuracy &amp; agreement</a>' in text and 'id="section-2"' in text
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "<p>Second &lt;paragraph&gt;.</p>" in text
    assert "polar &quot;rings&quot;" in text
    assert "http://" not in text and "https://" not in text
    assert "<link" not in text and "@import" not in text and "url(" not in text
    assert "<style>" in text


def test_images_are_embedded_exactly(tmp_path: Path, pngs: list[Path]) -> None:
    text = build_html_report(sections(pngs), tmp_path / "report.html").read_text(encoding="utf-8")
    embedded = [base64.b64decode(m) for m in DATA_URI.findall(text)]
    assert embedded == [p.read_bytes() for p in pngs]
    assert re.findall(r'src="([^"]*)"', text) == [f"data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}"
                                                  for p in pngs]


def test_table_html() -> None:
    rows = [{"a": 1, "b": 0.123456, "c": "x<y"}, {"b": float("nan"), "d": True}]
    t = table_html(rows)
    assert re.findall(r"<th>(.*?)</th>", t) == ["a", "b", "c", "d"]
    cells = re.findall(r"<td[^>]*>(.*?)</td>", t)
    assert cells == ["1", "0.1235", "x&lt;y", "", "", "NaN", "", "True"]
    assert t.count('class="num"') == 3
    assert table_html([]) == ""
    assert "0.12" in table_html([{"b": 0.123456}], float_format="{:.2f}")


def test_zebra_and_offline_styling(tmp_path: Path) -> None:
    text = build_html_report([ReportSection("Only")], tmp_path / "r.html").read_text(encoding="utf-8")
    assert "nth-child(even)" in text and "max-width" in text and "system-ui" in text
    assert "<nav>" not in text  # no table of contents for one section


def test_written_atomically(tmp_path: Path, pngs: list[Path], monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    real = report.write_atomic

    def spy(path, write):
        calls.append(Path(path))
        real(path, write)

    monkeypatch.setattr(report, "write_atomic", spy)
    out = tmp_path / "site" / "report.html"
    build_html_report(sections(pngs), out)
    assert calls == [out]
    assert sorted(p.name for p in out.parent.iterdir()) == ["report.html"]


def test_bad_image_keeps_previous_report(tmp_path: Path, pngs: list[Path]) -> None:
    out = tmp_path / "report.html"
    build_html_report(sections(pngs), out)
    before = out.read_bytes()
    not_png = tmp_path / "notes.txt"
    not_png.write_text("hello")
    with pytest.raises(ImageDecodeError, match="notes.txt: not a PNG, JPEG or GIF image"):
        build_html_report([ReportSection("x", images=[("c", not_png)])], out)
    with pytest.raises(ImageDecodeError, match="missing.png: cannot read the image"):
        build_html_report([ReportSection("x", images=[("c", tmp_path / "missing.png")])], out)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix not in {".png", ".txt"}) == ["report.html"]


def test_matplotlib_figure_is_embedded(tmp_path: Path) -> None:
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [1, 0])
    uri = image_data_uri(fig)
    plt.close(fig)
    assert uri.startswith("data:image/png;base64,")
    assert base64.b64decode(uri.split(",", 1)[1]).startswith(b"\x89PNG")
    assert html.escape(uri) == uri
