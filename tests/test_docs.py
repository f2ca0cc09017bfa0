"""The documentation: it builds warning-free (nitpicky: a broken cross-reference fails), every module
and every command has its page, and the README's links into docs/ point at files that exist."""

from __future__ import annotations

import argparse
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import viewvote
from viewvote.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MAX_README_LINES = 250


def _modules() -> list[str]:
    return ["viewvote", *(m.name for m in pkgutil.walk_packages(viewvote.__path__, "viewvote."))]


def _commands() -> list[str]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


@pytest.fixture(scope="module")
def html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The HTML build, once: ``sphinx-build -W --keep-going -n`` as CI runs it."""
    out = tmp_path_factory.mktemp("docs") / "html"
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-n", "-q", "-b", "html", "docs", str(out)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, f"the docs build failed:\n{done.stdout[-5000:]}\n{done.stderr[-10000:]}"
    return out


@pytest.mark.slow
def test_the_docs_build_without_warnings_and_have_their_pages(html: Path) -> None:
    assert (html / "index.html").is_file()
    for page in ("getting-started", "accuracy", "benchmarks", "reliability", "gallery", "layout", "api/index"):
        assert (html / f"{page}.html").is_file(), page
    for module in ("viewvote", "viewvote.aggregate.votes", "viewvote.pipeline.api", "viewvote.views"):
        page = html / "_generated" / "api" / f"{module}.html"
        assert page.is_file(), module
        assert f'id="module-{module}"' in page.read_text("utf-8")
    votes = (html / "_generated" / "api" / "viewvote.aggregate.votes.html").read_text("utf-8")
    assert 'id="viewvote.aggregate.votes.majority_vote"' in votes
    for command in _commands():
        page = html / "commands" / f"{command}.html"
        assert page.is_file(), f"no page for 'viewvote {command}'"
        assert f"usage: viewvote {command}" in page.read_text("utf-8"), command  # the generated usage text
    gallery = (html / "gallery.html").read_text("utf-8")
    assert gallery.count("<img") >= 8  # the figures drawn at build time and the committed ones


@pytest.mark.slow
def test_every_module_is_in_the_api_reference(html: Path) -> None:
    index = (html / "py-modindex.html").read_text("utf-8")
    listed = set(re.findall(r'<code class="xref">(viewvote[\w.]*)</code>', index))
    missing = [m for m in _modules() if m not in listed]
    assert missing == [], f"modules missing from the API reference: {missing}"


def test_the_readme_is_a_front_page_whose_links_exist() -> None:
    text = README.read_text("utf-8")
    lines = text.splitlines()
    assert len(lines) <= MAX_README_LINES
    commands = [line.strip() for line in lines if line.startswith("    apt-get ")]
    assert commands[0].endswith(".venv/bin/viewvote demo"), "the first command installs and runs the demo"
    assert "pip install -e '.[test]'" in commands[1] and commands[1].endswith(".venv/bin/python -m pytest")
    links = re.findall(r"\]\((docs/[^)#\s]+)(?:#[^)\s]*)?\)", text)
    assert len(links) >= 10, "the README links into the docs"
    broken = sorted({link for link in links if not (ROOT / link).is_file()})
    assert broken == []
