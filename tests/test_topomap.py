"""TopoMap: ranking rooms by a text query, routes through doorways, objects of a room, the graph."""

import numpy as np
import pytest
from map_fakes import WordEmbedder, corridor_bundle
from shapely.geometry import box

from questmaps.errors import BundleError, InputError
from questmaps.topomap.bundle import write_bundle
from questmaps.topomap.query import TopoMap, answer, build_graph, room_node
from questmaps.topomap.records import MapRoom, MapTransition


@pytest.fixture()
def tm():
    e = WordEmbedder()
    return TopoMap(corridor_bundle(6, embedder=e), embedder=e)


def test_query_ranks_the_matching_rooms_first(tm):
    hits = tm.query("where is the toilet", top_k=3)
    assert [h.label for h in hits[:2]] == ["bathroom", "bathroom"]
    assert hits[0].score >= hits[1].score >= hits[2].score
    assert hits[0].score > 0.3 > hits[2].score
    assert "toilet" in hits[0].objects
    assert len(tm.query("oven", top_k=100)) == 6  # top_k is capped by the number of rooms


def test_query_is_one_encode_and_matches_brute_force():
    e = WordEmbedder()
    tm = TopoMap(corridor_bundle(300, embedder=e), embedder=e)
    calls = e.calls
    hits = tm.query("stove and pillow", top_k=10)
    assert e.calls == calls + 1
    q = e.encode(["stove and pillow"])[0]
    brute = sorted((float(r.embedding @ q) for r in tm.bundle.rooms), reverse=True)[:10]
    np.testing.assert_allclose([h.score for h in hits], brute, rtol=1e-6)


def test_bad_queries(tm):
    with pytest.raises(InputError, match="empty"):
        tm.query("   ")
    with pytest.raises(InputError, match="top_k"):
        tm.query("oven", top_k=0)


def test_rooms_without_embeddings_cannot_be_queried():
    b = corridor_bundle(2)
    for r in b.rooms:
        r.embedding = None
    with pytest.raises(BundleError, match="no room has an embedding"):
        TopoMap(b, embedder=WordEmbedder()).query("oven")


def test_embedder_mismatch_is_refused():
    with pytest.raises(BundleError, match="fake-words.*dim 64.*other.*dim 32"):
        TopoMap(corridor_bundle(2), embedder=WordEmbedder(dim=32, name="other"))


def test_route_follows_doorways(tm):
    r = tm.route(0, 4)
    assert r.rooms == (0, 1, 2, 3, 4) and r.transitions == (0, 1, 2, 3)
    assert 12.0 < r.length_m < 14.0  # 3.2 m between centres, four times
    assert tm.route(2, 2).rooms == (2,)


def test_route_prefers_the_shorter_walk_not_fewer_doors():
    b = corridor_bundle(4)  # room centres at x = 1.5, 4.7, 7.9, 11.1 (y = 1.5)
    # one door 0 <-> 3 whose centre (4.6, 3.1) is off the line: 10.2 m walked vs 9.6 m through 1, 2
    b.transitions.append(MapTransition(7, 0, box(0, 3, 9.2, 3.2), 0, 3, 0.5))
    assert TopoMap(b, embedder=WordEmbedder()).route(0, 3).rooms == (0, 1, 2, 3)
    # the same pair joined through a door on the straight line: 9.6 m in one step, and fewer doors
    b.transitions[-1] = MapTransition(7, 0, box(6.2, 1.4, 6.4, 1.6), 0, 3, 0.5)
    b.transitions = [t for t in b.transitions if t.transition_id != 1]  # and 1 <-> 2 is closed
    r = TopoMap(b, embedder=WordEmbedder()).route(0, 3)
    assert r.rooms == (0, 3) and r.transitions == (7,)


def test_route_errors():
    b = corridor_bundle(3)
    closet = WordEmbedder().encode(["closet"])[0]
    b.rooms.append(MapRoom(9, 0, box(20, 0, 23, 3), "closet", 0.5, closet, 0.9, 0))  # no doorway
    tm = TopoMap(b, embedder=WordEmbedder())
    with pytest.raises(InputError, match="no route"):
        tm.route(0, 9)
    assert tm.connected(0, 2) and not tm.connected(0, 9)
    out = answer(tm, "closet", from_room=0)  # the best match cannot be reached: said, not raised
    assert out["route"] is None and "no route" in out["route_note"]
    with pytest.raises(InputError, match="no room 42"):
        tm.route(0, 42)


def test_resolve_room(tm):
    assert tm.resolve_room("3") == 3
    assert tm.resolve_room("Bedroom") in (1, 4)
    with pytest.raises(InputError, match="no room is called 'garage'"):
        tm.resolve_room("garage")
    with pytest.raises(InputError, match="no room 99"):
        tm.resolve_room(99)


def test_objects_of_a_room(tm):
    assert sorted(o.caption for o in tm.objects_in(2)) == ["sink", "toilet"]
    hits = tm.query_objects("a toilet", rooms=[2, 5])
    assert [h.caption for h in hits[:2]] == ["toilet", "toilet"] and {h.room_id for h in hits} == {
        2,
        5,
    }
    assert tm.query_objects("a toilet", rooms=[]) == []


def test_graph_structure():
    g = build_graph(corridor_bundle(3))
    kinds = [d["kind"] for _, d in g.nodes(data=True)]
    assert kinds.count("level") == 1 and kinds.count("room") == 3 and kinds.count("object") == 6
    assert g.has_edge("level/0", room_node(1)) and g.has_edge(room_node(1), "object/2")
    assert g[room_node(0)][room_node(1)]["relation"] == "transition"
    assert not g.has_edge(room_node(0), room_node(2))


def test_answer_and_load(tmp_path):
    e = WordEmbedder()
    write_bundle(corridor_bundle(5, embedder=e), tmp_path / "b")
    tm = TopoMap.load(tmp_path / "b", embedder=e)
    out = answer(tm, "a pillow", top_k=2, from_room="0")
    assert (
        out["rooms"][0]["label"] == "bedroom"
        and out["rooms"][0]["objects"][0]["caption"] == "pillow"
    )
    assert out["route"]["rooms"][0] == 0 and out["route"]["rooms"][-1] == out["rooms"][0]["room_id"]
    with pytest.raises(InputError, match="no room is called"):
        answer(tm, "a pillow", from_room="attic")
