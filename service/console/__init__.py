"""The web console's files: the page the daemon serves at ``/`` (docs/console.md), as package data.

Static files only, with no build step: `service.api.routes.console` serves them from `STATIC`, and the
third-party libraries they load (three.js, uPlot) are in ``static/vendor/`` with their licences and a README
that says which version each is and where it came from.
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["STATIC"]

STATIC: Traversable = files(__name__).joinpath("static")
"""The console's folder: ``index.html``, its scripts and styles, and ``vendor/``."""
