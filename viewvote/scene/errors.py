"""The scene labelling's errors: a scene without a support, a scene that cannot be read."""

from __future__ import annotations

from ..errors import ViewvoteError


class SceneError(ViewvoteError):
    """A scene that cannot be labelled (unreadable, too few points, no support)."""


class NoSupportError(SceneError):
    """No table plane or bin floor was found under the objects."""
