"""The queryable topological map: levels > rooms > objects, rooms <-> rooms through doorways.

``TopoMap.load(bundle_dir).query("a place to cook")`` ranks rooms by the cosine between the query's
text embedding and the room embeddings (paper Sec. IV-C); ``route`` finds the room-level path
through doorways; ``query_objects`` ranks the objects inside chosen rooms.

The graph itself is ``questmaps.topomap.graph``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from questmaps.errors import BundleError, InputError
from questmaps.topomap.bundle import read_bundle
from questmaps.topomap.graph import build_graph, room_node
from questmaps.topomap.records import MapBundle


@dataclass(frozen=True)
class RoomHit:
    """A ranked room. score: cosine similarity in [-1, 1] between query and room embedding."""

    room_id: int
    level: int
    label: str
    label_score: float
    score: float
    objects: tuple[str, ...]


@dataclass(frozen=True)
class ObjectHit:
    """A ranked object. centroid: (3,) world metres; score: cosine similarity in [-1, 1]."""

    object_id: int
    room_id: int
    caption: str
    score: float
    centroid: tuple[float, float, float]


@dataclass(frozen=True)
class Route:
    """A room-level path: rooms in walking order, the doorway ids crossed, about how far (m)."""

    rooms: tuple[int, ...]
    transitions: tuple[int, ...]
    length_m: float


class TopoMap:
    """A map bundle loaded for queries.

    embedder: a ``questmaps.embed.TextEmbedder`` in the bundle's embedding space; when None it is
    built from the bundle's recorded embedder name on the first query and kept.
    path: the bundle folder, named in error messages.
    runtime: where that built embedder runs (``auto`` | ``onnx`` | ``torch``; the map config's
        ``map.runtime``, see ``questmaps.runtime``).
    """

    def __init__(self, bundle: MapBundle, *, embedder=None, path: str | Path | None = None,
                 runtime: str = "auto") -> None:
        self.bundle = bundle
        self.runtime = runtime
        self.path = None if path is None else Path(path)  # named in error messages
        self.graph = build_graph(bundle)
        self._embedder = embedder
        if embedder is not None:
            self._check_embedder(embedder)
        self._rooms = {r.room_id: r for r in bundle.rooms}
        with_emb = [r for r in bundle.rooms if r.embedding is not None]
        self._room_ids = np.array([r.room_id for r in with_emb], np.int64)
        dim = max(bundle.embedding_dim, 1)
        self._room_matrix = (
            np.stack([r.embedding for r in with_emb]).astype(np.float32)
            if with_emb
            else np.zeros((0, dim), np.float32)
        )
        self._objects_by_room: dict[int, np.ndarray] = {}
        rid = bundle.objects.frame["room_id"].to_numpy()
        for room_id in self._rooms:
            self._objects_by_room[room_id] = np.flatnonzero(rid == room_id)

    @classmethod
    def load(cls, path: str | Path, *, embedder=None, runtime: str = "auto") -> TopoMap:
        """Read the bundle at ``path`` (``BundleError`` when missing or of another schema)."""
        return cls(read_bundle(path), embedder=embedder, path=path, runtime=runtime)

    # -- embedding ---------------------------------------------------------------------------
    def _check_embedder(self, embedder) -> None:
        b = self.bundle
        if b.embedding_dim and (
            embedder.dim != b.embedding_dim or (b.embedder and embedder.name != b.embedder)
        ):
            raise BundleError(
                f"the bundle's embeddings come from {b.embedder!r} (dim {b.embedding_dim}); "
                f"the query embedder is {embedder.name!r} (dim {embedder.dim})",
                self.path,
            )

    @property
    def embedder(self):
        if self._embedder is None:
            if not self.bundle.embedder:
                raise BundleError(self._no_embedding_message(), self.path)
            from questmaps.embed import build_text_embedder

            emb = build_text_embedder(self.bundle.embedder, runtime=self.runtime)
            self._check_embedder(emb)
            self._embedder = emb
        return self._embedder

    def _no_embedding_message(self) -> str:
        return (
            "no room has an embedding (no objects were found or given when mapping); "
            "queries need objects: map again with --objects FILE"
        )

    def embed_query(self, text: str) -> np.ndarray:
        """float32 (D,) unit-norm embedding of ``text``. Raises InputError for an empty query."""
        if not isinstance(text, str) or not text.strip():
            raise InputError('the query is empty; ask for something, e.g. "a place to cook"')
        return self.embedder.encode([text.strip()])[0]

    def room_scores(self, text: str) -> dict[int, float]:
        """Cosine similarity of ``text`` to every room that has an embedding, by room id."""
        if len(self._room_ids) == 0:
            raise BundleError(self._no_embedding_message(), self.path)
        s = self._room_matrix @ self.embed_query(text)
        return {int(i): float(v) for i, v in zip(self._room_ids, s)}

    # -- queries -----------------------------------------------------------------------------
    def query(self, text: str, top_k: int = 5) -> list[RoomHit]:
        """Rooms ranked by cosine similarity to ``text`` (best first, at most ``top_k``).

        One matrix product over all room embeddings; rooms without an embedding are not ranked.
        """
        if top_k < 1:
            raise InputError(f"top_k must be >= 1, got {top_k}")
        if len(self._room_ids) == 0:
            raise BundleError(self._no_embedding_message(), self.path)
        scores = self._room_matrix @ self.embed_query(text)
        k = min(top_k, len(scores))
        top = np.argpartition(-scores, k - 1)[:k] if k < len(scores) else np.arange(len(scores))
        top = top[np.argsort(-scores[top], kind="stable")]
        return [self._hit(int(self._room_ids[i]), float(scores[i])) for i in top]

    def _hit(self, room_id: int, score: float) -> RoomHit:
        r = self._rooms[room_id]
        caps = self.bundle.objects.frame["caption"].to_numpy()[self._objects_by_room[room_id]]
        return RoomHit(room_id, r.level, r.label, r.label_score, score, tuple(str(c) for c in caps))

    def objects_in(self, room_id: int) -> list[ObjectHit]:
        """All objects of room ``room_id`` (score NaN: not ranked); InputError for no such room."""
        self._require_room(room_id)
        return [self._object(i, float("nan")) for i in self._objects_by_room[room_id]]

    def _object(self, i: int, score: float) -> ObjectHit:
        if not hasattr(self, "_object_columns"):  # numpy copies: pandas access per row is slow
            f = self.bundle.objects.frame
            self._object_columns = (
                f["object_id"].to_numpy(np.int64),
                f["room_id"].to_numpy(np.int64),
                f["caption"].astype(str).to_numpy(),
            )
        ids, rooms, caps = self._object_columns
        c = self.bundle.objects.centroids[i]
        return ObjectHit(
            int(ids[i]), int(rooms[i]), str(caps[i]), score, (float(c[0]), float(c[1]), float(c[2]))
        )

    def query_objects(
        self, text: str, *, rooms: list[int] | None = None, top_k: int | None = None
    ) -> list[ObjectHit]:
        """Objects (in ``rooms``, default all) by the cosine of their embedding to ``text``."""
        if rooms is None:
            idx = np.arange(len(self.bundle.objects))
        else:
            for r in rooms:
                self._require_room(r)
            idx = (
                np.concatenate([self._objects_by_room[r] for r in rooms])
                if rooms
                else np.zeros(0, np.int64)
            )
        if len(idx) == 0:
            return []
        q = self.embed_query(text)
        scores = self.bundle.objects.embeddings[idx] @ q
        order = np.argsort(-scores, kind="stable")[: top_k or len(idx)]
        return [self._object(int(idx[j]), float(scores[j])) for j in order]

    # -- rooms and routes --------------------------------------------------------------------
    def _require_room(self, room_id: int) -> None:
        if room_id not in self._rooms:
            known = ", ".join(str(r) for r in sorted(self._rooms)) or "none"
            raise InputError(f"no room {room_id} in this map (rooms: {known})", self.path)

    def resolve_room(self, spec: str | int) -> int:
        """A room id from ``spec``: an id ("3") or a label ("kitchen"; the most confident one)."""
        s = str(spec).strip()
        if s.lstrip("-").isdigit():
            self._require_room(int(s))
            return int(s)
        named = [r for r in self.bundle.rooms if r.label.lower() == s.lower()]
        if not named:
            labels = sorted({r.label for r in self.bundle.rooms})
            raise InputError(
                f"no room is called {s!r} (ids {sorted(self._rooms)} or labels {labels})", self.path
            )
        return max(named, key=lambda r: -1.0 if np.isnan(r.label_score) else r.label_score).room_id

    def _doorway_graph(self) -> nx.Graph:
        """The rooms-only subgraph: room nodes joined by transition edges."""
        return self.graph.edge_subgraph(
            [(u, v) for u, v, d in self.graph.edges(data=True) if d.get("relation") == "transition"]
        )

    def connected(self, from_room: int, to_room: int) -> bool:
        """Whether doorways join the two rooms (InputError for an unknown room)."""
        self._require_room(from_room)
        self._require_room(to_room)
        g, a, b = self._doorway_graph(), room_node(from_room), room_node(to_room)
        return a == b or (a in g and b in g and nx.has_path(g, a, b))

    def route(self, from_room: int, to_room: int) -> Route:
        """Shortest room-level path through doorways (Dijkstra on walked metres).

        Raises InputError for an unknown room, or when no doorways connect the two rooms.
        """
        self._require_room(from_room)
        self._require_room(to_room)
        rooms_only = self._doorway_graph()
        a, b = room_node(from_room), room_node(to_room)
        if a == b:
            return Route((from_room,), (), 0.0)
        try:
            nodes = nx.shortest_path(rooms_only, a, b, weight="weight")
        except (nx.NetworkXNoPath, nx.NodeNotFound):
            raise InputError(
                f"no route through doorways from room {from_room} to room {to_room}", self.path
            ) from None
        doors, length = [], 0.0
        for u, v in itertools.pairwise(nodes):
            e = rooms_only[u][v]
            doors.append(e["transitions"][0])
            length += e["weight"]
        return Route(tuple(int(n.split("/")[1]) for n in nodes), tuple(doors), round(length, 3))


def answer(
    tm: TopoMap,
    text: str,
    *,
    top_k: int = 5,
    from_room: str | int | None = None,
    objects_per_room: int = 5,
) -> dict:
    """Everything ``questmaps query`` shows, as a JSON-serialisable dict.

    rooms: the ``top_k`` best rooms (room_id, level, label, label_score, score) each with its
    objects ranked by similarity to ``text`` (at most ``objects_per_room``; ``num_objects`` counts
    them all); route (only with ``from_room``, an id or a label): the room-level path from there
    through doorways to the best room.
    """
    hits = tm.query(text, top_k=top_k)
    rooms = []
    for h in hits:
        objs = tm.query_objects(text, rooms=[h.room_id], top_k=objects_per_room)
        rooms.append(
            {
                "room_id": h.room_id,
                "level": h.level,
                "label": h.label,
                "label_score": None if np.isnan(h.label_score) else round(h.label_score, 4),
                "score": round(h.score, 4),
                "num_objects": len(h.objects),
                "objects": [
                    {
                        "object_id": o.object_id,
                        "caption": o.caption,
                        "score": round(o.score, 4),
                        "centroid": [round(v, 3) for v in o.centroid],
                    }
                    for o in objs
                ],
            }
        )
    out = {
        "query": text,
        "scene_id": tm.bundle.scene_id,
        "embedder": tm.bundle.embedder,
        "rooms": rooms,
    }
    if from_room is not None:
        start = tm.resolve_room(from_room)  # an unknown room is the user's error: raise
        goal = hits[0].room_id
        if not tm.connected(start, goal):  # a gap in the doorway graph is an answer, not an error
            out["route"] = None
            out["route_note"] = f"no route through doorways from room {start} to room {goal}"
            return out
        r = tm.route(start, goal)
        out["route"] = {
            "from": start,
            "to": goal,
            "rooms": list(r.rooms),
            "labels": [tm.bundle.room(i).label for i in r.rooms],
            "transitions": list(r.transitions),
            "length_m": r.length_m,
        }
    return out


def answer_table(result: dict):
    """A rich Table of an ``answer`` dict (rank, room, label, score, its best-matching objects)."""
    from rich.table import Table

    t = Table(title=f'"{result["query"]}" in {result["scene_id"]}')
    for col in ("#", "room", "label", "score", "objects (best match first)"):
        t.add_column(col, justify="right" if col in ("#", "room", "score") else "left")
    for i, r in enumerate(result["rooms"], 1):
        objs = ", ".join(o["caption"] for o in r["objects"])
        more = r["num_objects"] - len(r["objects"])
        t.add_row(
            str(i),
            str(r["room_id"]),
            r["label"],
            f"{r['score']:.3f}",
            (objs + (f" (+{more} more)" if more > 0 else "")) or "-",
        )
    if result.get("route_note"):
        t.caption = result["route_note"]
    elif result.get("route"):
        rt = result["route"]
        path = " -> ".join(f"{lab} #{rid}" for rid, lab in zip(rt["rooms"], rt["labels"]))
        t.caption = f"route: {path}  ({len(rt['transitions'])} doorways, ~{rt['length_m']:.1f} m)"
    return t
