"""A user's own networks: model cards given by path, or registered by name with ``viewvote networks add``.

``get_network_spec('cards/products.toml')`` (and ``--network cards/products.toml``) reads the card
(:func:`~.cards.load_card`) and registers its spec under the card's name for this process;
``viewvote networks add CARD`` records the card's path in the user's config folder
(:func:`config_dir`, ``networks.json``), so that later runs, other processes (study workers, the
app's job worker) and ``networks list`` know the name. A card is read again whenever its files
change (size or modification time), so its weights id always carries the current file's hash.
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

from .._files import write_json_atomic
from ..errors import SettingsError
from .card_runners import card_of, card_spec
from .cards import CardError, ModelCard, card_beside, load_card, looks_like_path, network_key, read_card_table
from .formats import CARD_SUFFIX, model_files
from .registry import is_builtin, register_card_spec, register_source
from .spec import NetworkSpec

CONFIG_ENV = "VIEWVOTE_CONFIG"
"""Environment variable naming viewvote's config folder (default ``$XDG_CONFIG_HOME/viewvote``, ``~/.config/viewvote``)."""

REGISTERED_FILE = "networks.json"


def config_dir() -> Path:
    """viewvote's config folder: ``$VIEWVOTE_CONFIG``, else ``$XDG_CONFIG_HOME/viewvote``, else ``~/.config/viewvote``."""
    if os.environ.get(CONFIG_ENV):
        return Path(os.environ[CONFIG_ENV]).expanduser()
    return Path(os.environ.get("XDG_CONFIG_HOME") or "~/.config").expanduser() / "viewvote"


def registered_cards() -> dict[str, str]:
    """Name -> card path of the networks added with :func:`add_network` (an unreadable file counts as none)."""
    try:
        entries = _entries()
    except SettingsError:
        return {}
    return {str(k): str(v["card"]) for k, v in entries.items() if isinstance(v, dict) and isinstance(v.get("card"), str)}


def _entries() -> dict[str, dict[str, Any]]:
    """The added networks' records (name -> card, format, date); an unreadable file is a :class:`SettingsError`."""
    path = config_dir() / REGISTERED_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise SettingsError(f"{path}: not a registry of networks ({exc}); remove or fix it") from exc
    entries = data.get("networks") if isinstance(data, dict) else None
    return dict(entries) if isinstance(entries, dict) else {}


def _write_registered(entries: dict[str, dict[str, Any]]) -> None:
    write_json_atomic(config_dir() / REGISTERED_FILE, {"networks": entries})


def add_network(path: str | os.PathLike[str]) -> ModelCard:
    """Register the card (or model file or folder) at ``path`` under its name for later runs.

    Raises
    ------
    CardError
        The card cannot be used, or its name is a built-in network's or another card's.
    """
    spec = _cached(os.fspath(path))
    card = card_of(spec)
    assert card is not None
    if is_builtin(card.name):
        raise CardError(f"{card.source}: {card.name!r} is a built-in network; give the card another name (name = ...)")
    entries = _entries()
    source = str(card.card_path or card.path)
    known = entries.get(card.name)
    if known is not None and known.get("card") != source:
        raise CardError(
            f"{source}: a network named {card.name!r} is registered already from {known.get('card')}; "
            f"'viewvote networks remove {card.name}' first"
        )
    entries[card.name] = {"card": source, "format": card.format, "added": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    _write_registered(entries)
    register_card_spec(spec)
    return card


def remove_network(name: str) -> str:
    """Forget a registered card (its files are left alone); returns the card path it had.

    Raises
    ------
    SettingsError
        No card of that name is registered.
    """
    key = network_key(name)
    entries = _entries()
    if key not in entries:
        known = ", ".join(sorted(entries)) or "none"
        raise SettingsError(f"no network {name!r} was added with 'viewvote networks add' (added: {known})")
    source = str(entries.pop(key).get("card"))
    _write_registered(entries)
    return source


def describe_registered() -> list[dict[str, str]]:
    """One row per added card: name, format, card path and whether it is usable now (``'ok'`` or the problem)."""
    rows = []
    for name, source in sorted(registered_cards().items()):
        try:
            card = card_of(_cached(source))
            state, fmt = "ok", card.format if card is not None else "?"
        except SettingsError as exc:
            state, fmt = f"broken: {exc}", "?"
        rows.append({"name": name, "format": fmt, "source": source, "state": state})
    return rows


_CACHE: dict[str, tuple[tuple[tuple[int, int], ...], NetworkSpec]] = {}  # path -> (files' signature, spec)
_LOCK = threading.Lock()


def _signature(path: Path) -> tuple[tuple[int, int], ...]:
    """Size and modification time of a card and its model's files: a change means reading the card again."""
    if path.suffix.lower() == CARD_SUFFIX and path.is_file():
        try:
            model: Path | None = path.parent / str(read_card_table(path).get("file", ""))
        except CardError:  # load_card gives the error
            model = None
        card: Path | None = path
    else:
        model, card = path, card_beside(path)
    files = [f for f in (card, model) if f is not None and f.is_file()]
    if model is not None and model.exists():
        files += model_files(model)
    return tuple((st.st_size, st.st_mtime_ns) for st in (f.stat() for f in files))


def _cached(path: str) -> NetworkSpec:
    """The spec of the card at ``path``, read again only when its files changed (:func:`_signature`)."""
    key = Path(path).expanduser().absolute()  # not resolved: a link's own name and the card beside it count
    signature = _signature(key)
    with _LOCK:
        known = _CACHE.get(str(key))
        if known is not None and known[0] == signature:
            return known[1]
    spec = card_spec(load_card(key))
    with _LOCK:
        _CACHE[str(key)] = (signature, spec)
    return spec


class UserNetworks:
    """The :class:`~.registry.NetworkSource` of model cards: paths, and names added with :func:`add_network`."""

    def resolve(self, name: str) -> NetworkSpec | None:
        if looks_like_path(name):
            if not Path(name).expanduser().exists():
                raise CardError(f"{name}: no such file or folder")
            return register_card_spec(_cached(name))
        source = registered_cards().get(network_key(name))
        if source is None:
            return None
        try:
            return register_card_spec(_cached(source))
        except CardError as exc:
            raise CardError(f"network {name!r} (added from {source}): {exc}") from exc

    def names(self) -> list[str]:
        return sorted(registered_cards())


register_source(UserNetworks())
