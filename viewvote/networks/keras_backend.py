"""Importing Keras 3 on the torch backend (the zoo's Keras networks and the Keras files of model cards)."""

from __future__ import annotations

import os
import sys
from typing import Any

from .._extras import require
from ..errors import ViewvoteError


def import_keras() -> Any:
    """Import Keras 3 on the torch backend.

    Sets ``KERAS_BACKEND=torch`` unless it is set already.

    Raises
    ------
    MissingExtraError
        keras is not installed (the message names the extra).
    ViewvoteError
        ``KERAS_BACKEND`` names another backend, or keras was already imported with another backend.
    """
    backend = os.environ.get("KERAS_BACKEND", "").strip()
    if "keras" not in sys.modules and backend not in ("", "torch"):
        raise ViewvoteError(
            f"KERAS_BACKEND={backend!r}: viewvote's Keras networks run on the torch backend; "
            "unset KERAS_BACKEND or set it to 'torch'"
        )
    os.environ.setdefault("KERAS_BACKEND", "torch")
    keras = require("keras", "keras", "Keras networks")
    active = keras.backend.backend()
    if active != "torch":
        raise ViewvoteError(
            f"keras was already imported with the {active!r} backend; viewvote's Keras networks "
            "need KERAS_BACKEND=torch set before keras is first imported"
        )
    return keras
