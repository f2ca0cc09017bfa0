"""Sphinx configuration of the viewvote documentation.

Build it (offline, warning-free: a broken reference fails the build)::

    sphinx-build -W -b html docs docs/_build/html

Three things are generated into ``docs/_generated/`` (not committed) before the pages are read,
so that they never go stale:

* ``usage/*.txt``: the ``--help`` text of every command, from :func:`viewvote.cli.build_parser`;
* ``api/*.rst``: one API page per module of the package, found by walking it (a new module gets a
  page without editing the docs);
* ``gallery/``: the figures of an evaluation of the bundled scan, drawn by the display objects of
  :mod:`viewvote.report.figures` (about 10 s), and of the stored benchmark results.
"""

from __future__ import annotations

import argparse
import ast
import builtins
import functools
import importlib
import importlib.util
import inspect
import json
import os
import pkgutil
import re
import sys
import tempfile
import types
from pathlib import Path
from typing import TypeVar

from docutils import nodes
from sphinx import addnodes
from sphinx.pycode import ModuleAnalyzer
from sphinx.util.docutils import SphinxDirective

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
sys.path.insert(0, str(ROOT))

import viewvote  # noqa: E402  (after the path: the docs build from a checkout too)
from viewvote.settings import use_passive_openmp  # noqa: E402

use_passive_openmp()  # torch's OpenMP threads spin while they wait: as the CLI does, before torch is imported

# -- Project -----------------------------------------------------------------------------------

project = "viewvote"
author = "the viewvote authors"
copyright = "the viewvote authors, Apache-2.0"
release = version = viewvote.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.viewcode",
    "numpydoc",
]
# No sphinx.ext.intersphinx: the build must not touch the network.

exclude_patterns = ["_build", "_generated/api/toctree.rst", "_generated/gallery/*.rst"]  # included, not pages
templates_path: list[str] = []
root_doc = "index"
default_role = "literal"  # `x` in a page is code, as in the README
nitpicky = True  # every cross-reference must resolve (sphinx-build -W turns a miss into an error)

# -- autodoc, autosummary, numpydoc ------------------------------------------------------------

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_class_signature = "mixed"
autodoc_preserve_defaults = True  # show `DEFAULT_NETWORK`, not the value it had on the build machine
autosummary_generate = False  # the API pages are generated below, one per module
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc's tables would repeat them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

# Cross-references are resolved as Python resolves names (``missing-reference`` below): a name a
# docstring uses is looked up in its module's namespace (imports included), so ``SettingsError`` in
# a module that imports it, or ``viewvote.classify.Predictions`` (a re-export), links to where the
# object is documented; a name of another installed library resolves but cannot link (no
# intersphinx: the build is offline). What is left must match these patterns or fails the build.
nitpick_ignore_regex = [
    # private names (an underscore): not documented on purpose; they appear in signatures
    ("py:.*", r"(viewvote\.)?([\w.]+\.)?_\w+"),
    # type variables
    ("py:.*", r"(viewvote\.[\w.]+\.)?[A-Z]"),
]

# -- HTML --------------------------------------------------------------------------------------

html_theme = "pydata_sphinx_theme"
html_title = f"viewvote {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "collapse_navigation": True,  # each page's sidebar holds its own section only: the build is faster
    "navigation_depth": 2,
    "show_toc_level": 2,
    "navbar_align": "left",
    "header_links_before_dropdown": 8,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_show_sourcelink = False
html_static_path: list[str] = []
# pages without sub-pages: no empty navigation column
html_sidebars = {
    page: [] for page in ("index", "getting-started", "accuracy", "benchmarks", "reliability", "gallery", "layout", "licences")
}

# -- Generated sources -------------------------------------------------------------------------


def _write(path: Path, text: str) -> None:
    """Write ``text`` if it differs (an unchanged file does not make Sphinx reread its pages)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text("utf-8") != text:
        path.write_text(text, "utf-8")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def write_usage(out: Path) -> list[str]:
    """``out/<command>.txt``: ``viewvote COMMAND --help``; ``out/<command>-<action>.txt`` for actions."""
    from viewvote.cli import build_parser

    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "88"  # argparse wraps to the terminal: fixed, for the same text everywhere
    parser = build_parser()
    _write(out / "viewvote.txt", parser.format_help())
    commands = []
    for name, sub in _subparsers(parser).items():
        commands.append(name)
        _write(out / f"{name}.txt", sub.format_help())
        for action, subsub in _subparsers(sub).items():
            _write(out / f"{name}-{action}.txt", subsub.format_help())
    if columns is None:
        del os.environ["COLUMNS"]
    else:
        os.environ["COLUMNS"] = columns
    return commands


def package_modules() -> list[str]:
    """Every module of viewvote, ``viewvote`` first (pkgutil imports the packages, not the modules)."""

    def fail(name: str) -> None:
        raise ImportError(f"cannot import {name} while walking the package")

    walked = [m.name for m in pkgutil.walk_packages(viewvote.__path__, "viewvote.", onerror=fail)]
    return ["viewvote", *sorted(walked)]


def _is_package(module: types.ModuleType) -> bool:
    return hasattr(module, "__path__")


@functools.cache
def _source_tree(name: str) -> ast.Module | None:
    if name.endswith(".__main__"):
        return None
    try:
        return ast.parse(inspect.getsource(importlib.import_module(name)))
    except (OSError, TypeError, ImportError):
        return None


def _top_level(body: list[ast.stmt]) -> list[ast.stmt]:
    """The statements of a module body, with those inside top-level ``if`` and ``try`` blocks."""
    out: list[ast.stmt] = []
    for node in body:
        out.append(node)
        if isinstance(node, ast.If):
            out += _top_level(node.body) + _top_level(node.orelse)
        elif isinstance(node, ast.Try):
            out += _top_level(node.body) + _top_level(node.orelse) + _top_level(node.finalbody)
            for handler in node.handlers:
                out += _top_level(handler.body)
    return out


@functools.cache
def defined_names(name: str) -> tuple[str, ...]:
    """The names a module's own source binds at its top level (not by importing them), in order."""
    tree = _source_tree(name)
    found: list[str] = []
    for node in _top_level(tree.body) if tree else []:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            found.append(node.name)
        elif isinstance(node, ast.Assign):
            found += [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            found.append(node.target.id)
    return tuple(dict.fromkeys(found))


@functools.cache
def imported_names(name: str) -> dict[str, str]:
    """What each name imported anywhere in a module (``TYPE_CHECKING`` and function bodies too) stands for."""
    tree = _source_tree(name)
    if tree is None:
        return {}
    module = sys.modules[name]
    package = name if _is_package(module) else name.rpartition(".")[0]
    found: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, node.module] if node.module else parts)
            else:
                base = node.module or ""
            for alias in node.names:
                found.setdefault(alias.asname or alias.name, f"{base}.{alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname:
                    found.setdefault(alias.asname, alias.name)
                else:
                    top = alias.name.partition(".")[0]
                    found.setdefault(top, top)
    return found


def _import(name: str) -> types.ModuleType | None:
    if name.endswith("__main__"):
        return None
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def canonical(dotted: str, depth: int = 0) -> str | None:
    """Where the Python name ``dotted`` is defined: ``viewvote.classify.Predictions`` ->
    ``viewvote.classify.scores.Predictions``; a name of another library is returned as it is,
    a viewvote name that does not exist gives None."""
    if not (dotted == "viewvote" or dotted.startswith("viewvote.")):
        return dotted
    if depth > 20:
        return None
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        module = _import(".".join(parts[:i]))
        if module is not None:
            break
    else:
        return None
    modname, rest = module.__name__, parts[i:]
    if not rest:
        return modname
    first = rest[0]
    if first in defined_names(modname):
        base, obj = f"{modname}.{first}", getattr(module, first, None)
    elif first in imported_names(modname):
        return canonical(".".join([imported_names(modname)[first], *rest[1:]]), depth + 1)
    elif inspect.isclass(getattr(module, first, None)) or inspect.isfunction(getattr(module, first, None)):
        obj = getattr(module, first)
        return canonical(".".join([obj.__module__, obj.__qualname__, *rest[1:]]), depth + 1)
    else:
        return None
    for attr in rest[1:]:
        if not inspect.isclass(obj):
            return None  # an attribute of an instance: nothing to check it against
        owner = next((c for c in obj.__mro__ if attr in vars(c) or attr in getattr(c, "__annotations__", {})), None)
        if owner is None:
            return None
        base = f"{owner.__module__}.{owner.__qualname__}.{attr}"
        obj = getattr(obj, attr, None)
    return base


_ROLE = re.compile(r":[\w:]+:`~?(?:[^`<]*<)?([^`>]+)>?`")


def summary(obj: object, module: str, name: str) -> str:
    """The first paragraph of an object's docstring, on one line, cross-references as plain code."""
    doc = None
    if inspect.isclass(obj) or inspect.isroutine(obj):
        doc = inspect.getdoc(obj)
    else:
        docs = ModuleAnalyzer.for_module(module).find_attr_docs()
        doc = "\n".join(docs.get(("", name), [])) or None
    first = (doc or "").strip().split("\n\n")[0]
    text = " ".join(first.split())
    return _ROLE.sub(lambda m: f"``{m.group(1).rpartition('.')[2] if '.' in m.group(1) else m.group(1)}``", text)


def _reexports(package: str) -> str:
    """A table of the names a package re-exports, each linked to where it is defined."""
    module = sys.modules[package]
    names = []
    for name in getattr(module, "__all__", ()):
        if isinstance(getattr(module, name, None), types.ModuleType) or name in defined_names(package):
            continue
        target = canonical(f"{package}.{name}")
        if target and target.startswith("viewvote.") and target != f"{package}.{name}":
            names.append(f"{package}.{name}")
    if not names:
        return ""
    head = ["", ".. rubric:: Re-exported names", "", ".. list-table::", "   :widths: 30 70", "   :class: api-table", ""]
    return "\n".join(head + api_rows(names, role_targets=True)) + "\n"


def _undocumented_data(name: str) -> list[str]:
    """Public names a module assigns that have no doc comment (autodoc leaves those out)."""
    module = sys.modules[name]
    docs = ModuleAnalyzer.for_module(name).find_attr_docs()
    out = []
    for key in defined_names(name):
        value = getattr(module, key, None)
        if key.startswith("_") or ("", key) in docs or key not in vars(module):
            continue
        if inspect.isclass(value) or inspect.isroutine(value) or isinstance(value, types.ModuleType | TypeVar):
            continue
        out.append(key)
    return out


def _imported_data(name: str) -> list[str]:
    """Public names of a module that it imports and that are neither classes, functions nor modules."""
    module = sys.modules[name]
    return sorted(
        key
        for key, value in vars(module).items()
        if not key.startswith("_")
        and key not in defined_names(name)
        and not (inspect.isclass(value) or inspect.isroutine(value) or isinstance(value, types.ModuleType))
    )


def _title(text: str) -> str:
    return f"{text}\n{'=' * len(text)}\n"


def write_api(out: Path) -> list[str]:
    """One page per module; a package's page lists its modules. Returns the top-level pages."""
    modules = package_modules()
    children: dict[str, list[str]] = {m: [] for m in modules}
    for name in modules:
        if name != "viewvote":
            parent = name.rpartition(".")[0]
            children[parent].append(name)
    wanted = {"toctree.rst"}
    for name in modules:
        wanted.add(f"{name}.rst")
        if name.endswith(".__main__"):  # importing it runs the command line
            body = (
                f".. py:module:: {name}\n\n"
                "``python -m viewvote ARGS`` runs the command line, as ``viewvote ARGS`` does "
                "(:func:`viewvote.cli.main.main`).\n"
            )
            _write(out / f"{name}.rst", _title(f"``{name}``") + "\n" + body)
            continue
        module = importlib.import_module(name)
        package = _is_package(module)
        text = [_title(f"``{name}``"), ""]
        # Every public name the module defines is documented (its __all__ is what it exports,
        # not all there is); what it imports is documented where it is defined.
        text += [f".. automodule:: {name}", "   :members:", "   :undoc-members:", "   :show-inheritance:"]
        text.append("   :ignore-module-all:")
        if imported := _imported_data(name):
            text.append(f"   :exclude-members: {', '.join(imported)}")
        text.append("")
        for data in _undocumented_data(name):  # autodoc skips data without a doc comment
            text += [f".. autodata:: {name}.{data}", *(["   :no-value:"] if len(repr(getattr(module, data))) > 80 else []), ""]
        if package:
            text.append(_reexports(name))
            if children[name] and name != "viewvote":
                text += ["", ".. rubric:: Modules", "", ".. toctree::", "   :maxdepth: 1", ""]
                text += [f"   {child}" for child in children[name]]
                text.append("")
        _write(out / f"{name}.rst", "\n".join(text))
    for stale in out.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()
    top = ["viewvote", *children["viewvote"]]
    toc = [".. toctree::", "   :maxdepth: 1", ""] + [f"   /_generated/api/{name}" for name in top]
    _write(out / "toctree.rst", "\n".join(toc) + "\n")
    return top


# -- The gallery -------------------------------------------------------------------------------


def _gallery_figures(out: Path) -> list[tuple[str, str, str]]:
    """Draw the figures; returns (file, caption, where it comes from) for each."""
    import numpy as np
    from PIL import Image

    from viewvote import ViewSphere, evaluate_model
    from viewvote.model.examples import get_example
    from viewvote.model.photos import bundled_photo_files
    from viewvote.render import contact_sheet
    from viewvote.report import figures_of
    from viewvote.study.report import RingSuccessDisplay, StudyAccuracyDisplay

    shown: list[tuple[str, str, str]] = []
    evaluation_source = (
        "``viewvote evaluate`` of the bundled frying pan against the bundled photos: "
        "EfficientNet-Lite0, 84 views (``--azimuth-step 30``), drawn at build time"
    )
    with tempfile.TemporaryDirectory() as tmp:  # the thumbnails are read from the store: use them inside
        evaluation = evaluate_model(
            get_example("frying_pan").path,
            "frying pan",
            negatives=bundled_photo_files(),
            views=ViewSphere(azimuth_step=30),
            store=Path(tmp) / "viewvote.db",
            n_boot=0,
            runtime="torch",
        )
        e = evaluation.networks[0]
        if e.views.thumbnails is not None:
            Image.fromarray(contact_sheet(e.views.thumbnails, columns=12, tile=96)).save(out / "contact_sheet.png")
            caption = "The 84 rendered views, ring by ring from the top, as ``viewvote render`` writes its contact sheet"
            shown.append(("contact_sheet.png", caption, evaluation_source))
        for stem, caption, figure in figures_of(e):
            if isinstance(figure, np.ndarray):
                Image.fromarray(figure).save(out / f"{stem}.png")
                shown.append((f"{stem}.png", caption, evaluation_source))
            else:
                figure.save(out / stem)
                shown.append((f"{stem}.svg", caption, evaluation_source))

    results = ROOT / "benchmarks" / "results"
    answers = json.loads((results / "answers.json").read_text("utf-8"))
    summary = [
        {**row, "views": 0, "render": 0, "interval": {"low": row["ci_low"], "high": row["ci_high"]}}
        for row in answers["accuracy"]
    ]
    title = "realscan: accuracy per network and aggregation (420 views)"
    StudyAccuracyDisplay.from_summary(summary, title=title).save(out / "study_accuracy")
    shown.append(
        (
            "study_accuracy.svg",
            "Accuracy on the realscan suite per network and aggregation, Wilson 95 % intervals (``viewvote study``)",
            "``benchmarks/results/answers.json`` (``python benchmarks/bench_answers.py``)",
        )
    )
    study = json.loads((results / "study.json").read_text("utf-8"))["suite"]
    RingSuccessDisplay.from_rings(study["rings"], "realscan: view success per polar ring").save(out / "study_rings")
    shown.append(
        (
            "study_rings.svg",
            "View success per polar ring, pooled over the realscan objects (``viewvote study``)",
            "``benchmarks/results/study.json`` (``python benchmarks/bench_study.py``)",
        )
    )
    return shown


_COMMITTED = [
    (
        "benchmarks/results/answers_budget.png",
        "Accuracy against the number of views, every aggregation",
        "``python benchmarks/bench_answers.py``",
    ),
    (
        "benchmarks/results/limits/wooden_two_layer_shelf.png",
        "An object no view of which the networks name: the wooden two-layer shelf",
        "``python benchmarks/bench_answers.py`` (``benchmarks/results/limits/``)",
    ),
    (
        "benchmarks/results/references_failures.png",
        "Recognition by example: failures, each query beside its nearest reference and its nearest same-category member",
        "``python benchmarks/bench_references.py``",
    ),
]


def write_gallery(out: Path) -> None:
    """``out/figures.rst`` (included by ``gallery.rst``) and the figures it shows."""
    out.mkdir(parents=True, exist_ok=True)
    drawn = _gallery_figures(out)
    groups = [
        ("An evaluation of the bundled scan", [f for f in drawn if not f[0].startswith("study_")]),
        ("A study", [f for f in drawn if f[0].startswith("study_")]),
    ]
    lines: list[str] = []
    for heading, figures in groups:
        lines += [heading, "-" * len(heading), ""]
        for file, caption, source in figures:
            lines += [f".. figure:: /_generated/gallery/{file}", "   :width: 100%", "", f"   {caption}. From {source}.", ""]
    lines += ["Stored benchmark figures", "------------------------", ""]
    for file, caption, source in _COMMITTED:
        lines += [f".. figure:: /../{file}", "   :width: 100%", "", f"   {caption}. From {source}.", ""]
    _write(out / "figures.rst", "\n".join(lines))


# -- The api-table directive -----------------------------------------------------------------


def _object(dotted: str) -> object:
    """Import the object a dotted name names (``viewvote.load_model``)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        module = _import(".".join(parts[:i]))
        if module is not None:
            obj: object = module
            for attr in parts[i:]:
                obj = getattr(obj, attr)
            return obj
    raise ImportError(dotted)


def api_rows(names: list[str], role_targets: bool = False) -> list[str]:
    """``list-table`` rows: each name linked, with the first paragraph of its docstring."""
    rows = []
    for name in names:
        obj = _object(name)
        target = canonical(name) or name
        if inspect.isclass(obj):
            role = "exc" if issubclass(obj, BaseException) else "class"
        elif inspect.isroutine(obj):
            role = "func"
        elif isinstance(obj, types.ModuleType):
            role = "mod"
        else:
            role = "data"
        where, _, short = target.rpartition(".")
        text = summary(obj, where if role == "data" else target, short) if role != "mod" else ""
        rows += [f"   * - :{role}:`~{target if role_targets else name}`", f"     - {text}"]
    return rows


class ApiTable(SphinxDirective):
    """``.. api-table::`` with one dotted name a line: a table of the names, linked, with their summaries."""

    has_content = True

    def run(self) -> list[nodes.Node]:
        names = [line.strip() for line in self.content if line.strip()]
        try:
            rows = api_rows(names)
        except (ImportError, AttributeError) as exc:
            raise self.error(f"api-table: no such object: {exc}") from exc
        text = "\n".join([".. list-table::", "   :widths: 30 70", "   :class: api-table", "", *rows])
        return self.parse_text_to_nodes(text)


# -- Events ------------------------------------------------------------------------------------


def _is_external(name: str) -> bool:
    """Whether ``name`` is a name of another installed module (numpy.ndarray, pathlib.Path, ...)."""
    top = name.partition(".")[0]
    if not top or top == "viewvote" or not top.isidentifier():
        return False
    try:
        return top in sys.modules or importlib.util.find_spec(top) is not None
    except (ImportError, ValueError):
        return False


def _resolve_as(app, env, node, contnode, target):
    domain = env.get_domain("py")
    new = node.deepcopy()
    new["reftarget"] = target
    if "refspecific" in new.attributes:
        del new["refspecific"]
    for role in dict.fromkeys((node["reftype"], "obj")):
        found = domain.resolve_xref(env, node.get("refdoc", env.docname), app.builder, role, target, new, contnode)
        if found is not None:
            return found
    return None


def _candidates(target: str, module: str | None, cls: str | None) -> list[str]:
    """Full names ``target`` may stand for where it is written: as Python resolves it in the
    docstring's class and module, then relative to the packages above the module."""
    if target.startswith("viewvote"):
        return [target]
    if not (module and module.startswith("viewvote")):
        return []
    found = [f"{module}.{cls}.{target}"] if cls else []
    parts = module.split(".")
    found += [".".join([*parts[:i], target]) for i in range(len(parts), 0, -1)]
    return found


def _python_target(target: str, module: str | None, cls: str | None) -> str | None:
    """The full name of the object ``target`` names in that context, or None."""
    for candidate in _candidates(target, module, cls):
        found = canonical(candidate)
        if found is not None:
            return found
    return None


def missing_reference(app, env, node, contnode):
    """Resolve a Python name the way Python would, from the module the docstring is in."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    if _is_external(target):
        return contnode  # another library's object: there is no page to link to offline
    for candidate in _candidates(target, node.get("py:module"), node.get("py:class")):
        found = canonical(candidate)
        if found is None or found == target:
            continue
        if not found.startswith("viewvote"):
            return contnode if _is_external(found) else None
        resolved = _resolve_as(app, env, node, contnode, found)
        if resolved is not None:
            return resolved
    return None


_BUILTINS = frozenset(name for name in dir(builtins) if not name.startswith("_")) | {"None"}


def qualify_annotations(app, doctree):
    """Give the names of annotations (``list[Figure]``) their full name before Sphinx's fuzzy
    search can find two objects of that name: the one the module means is the one it imports."""
    for node in doctree.findall(addnodes.pending_xref):
        if node.get("refdomain") != "py" or "refspecific" not in node.attributes:
            continue
        target = node.get("reftarget", "")
        if target in _BUILTINS or _is_external(target):  # nothing to link to offline: skip the fuzzy search
            node.replace_self(node.children)
            continue
        if target.startswith("viewvote"):
            continue
        found = _python_target(target, node.get("py:module"), node.get("py:class"))
        if found is not None and found.startswith("viewvote."):
            node["reftarget"] = found
            del node["refspecific"]
        elif found is not None and _is_external(found):  # matplotlib's Figure, not one of viewvote's
            node.replace_self(node.children)


def public_bases(app, name, obj, options, bases):
    """Show a private base class (a name with an underscore) as the public classes it derives from."""
    flat: list[type] = []
    for base in bases:
        stack = [base]
        while stack:
            b = stack.pop(0)
            if getattr(b, "__name__", "").startswith("_") and getattr(b, "__module__", "").startswith("viewvote"):
                stack[:0] = [c for c in b.__bases__ if c is not object]
            elif b not in flat:
                flat.append(b)
    bases[:] = flat or [object]


def dataclass_defaults(app, what, name, obj, options, sig, retann):
    """A dataclass field's ``default_factory`` shows as ``<factory>``, which is not Python and breaks the
    signature's parse: show ``...`` instead."""
    if sig and "<factory>" in sig:
        return sig.replace("<factory>", "..."), retann
    return None


def _one_numpydoc_template() -> None:
    """numpydoc compiles its docstring template anew for every docstring (a fifth of the build's
    time); compile it once per builder. Left as it is if numpydoc's internals differ."""
    from numpydoc import docscrape_sphinx, numpydoc

    needed = ("get_doc_object_orig", "SphinxClassDoc", "SphinxFunctionDoc", "SphinxObjDoc", "BuiltinTemplateLoader")
    if not all(hasattr(docscrape_sphinx, name) for name in needed):
        return
    templates: dict[int, object] = {}

    def get_doc_object(obj, what=None, doc=None, config=None, builder=None):
        config = {} if config is None else config
        if id(builder) not in templates:
            from jinja2 import FileSystemLoader
            from jinja2.sandbox import SandboxedEnvironment

            folders = [os.path.join(os.path.dirname(docscrape_sphinx.__file__), "templates")]
            if builder is not None:
                loader = docscrape_sphinx.BuiltinTemplateLoader()
                loader.init(builder, dirs=folders)
            else:
                loader = FileSystemLoader(folders)
            templates[id(builder)] = SandboxedEnvironment(loader=loader).get_template("numpydoc_docstring.rst")
        config["template"] = templates[id(builder)]
        return docscrape_sphinx.get_doc_object_orig(
            obj,
            what=what,
            doc=doc,
            config=config,
            class_doc=docscrape_sphinx.SphinxClassDoc,
            func_doc=docscrape_sphinx.SphinxFunctionDoc,
            obj_doc=docscrape_sphinx.SphinxObjDoc,
        )

    numpydoc.get_doc_object = get_doc_object


def setup(app):
    import numpydoc.numpydoc

    # numpydoc reads a signature out of the docstring of everything callable (for C functions,
    # which viewvote has none of): a third of the build's time, and it fails on type aliases
    # (``tuple[...]``). Signatures come from autodoc alone.
    for listener in list(app.events.listeners.get("autodoc-process-signature", [])):
        if listener.handler is numpydoc.numpydoc.mangle_signature:
            app.disconnect(listener.id)
    app.connect("autodoc-process-signature", dataclass_defaults)
    _one_numpydoc_template()
    app.add_directive("api-table", ApiTable)
    app.connect("missing-reference", missing_reference)
    app.connect("doctree-read", qualify_annotations)
    app.connect("autodoc-process-bases", public_bases)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


# -- Generate (when Sphinx reads this file) -------------------------------------------------------

COMMANDS = write_usage(GENERATED / "usage")
_missing_pages = [name for name in COMMANDS if not (DOCS / "commands" / f"{name}.rst").exists()]
if _missing_pages:
    raise RuntimeError(f"commands without a page in docs/commands/: {', '.join(_missing_pages)}")
API_PAGES = write_api(GENERATED / "api")
write_gallery(GENERATED / "gallery")
