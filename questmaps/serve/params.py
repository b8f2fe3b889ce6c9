"""The ``serve`` section of params.yaml: where the viewer listens and how much one request may ask."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ServeParams:
    """host / port: where ``questmaps serve`` listens (loopback unless told otherwise).

    max_query_chars: the longest query text accepted (longer: 422).
    max_top_k: the most rooms one query may ask for (more: 422).
    objects_per_room: objects listed with each ranked room (best match first).
    cloud_max_points: the 3D view's cloud is subsampled to at most this many points.
    """

    host: str = "127.0.0.1"
    port: int = 8000
    max_query_chars: int = 200
    max_top_k: int = 50
    objects_per_room: int = 5
    cloud_max_points: int = 200_000
