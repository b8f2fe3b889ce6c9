"""The ``serve`` section of params.yaml (``questmaps.config.ServeConfig``), by the name the viewer
uses."""

from questmaps.config.sections import ServeConfig as ServeParams

__all__ = ["ServeParams"]
