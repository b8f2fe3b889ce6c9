"""The web viewer of map bundles: ``create_app(path)`` (FastAPI) and ``serve(path)`` (uvicorn).

The page (``static/``) draws each level's floor plan, colours rooms by their similarity to a
query, lists the ranked rooms with their objects, draws routes through doorways and shows the
scan in 3D (three.js, vendored under ``static/vendor``). Everything is served by the package.
"""

from __future__ import annotations

from questmaps.serve.app import create_app
from questmaps.serve.params import ServeParams
from questmaps.serve.run import check_port, serve

__all__ = ["ServeParams", "check_port", "create_app", "serve"]
