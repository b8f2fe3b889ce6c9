import json

import pandas as pd
import pytest
from synth_fixtures import two_room_house, two_room_scene
from typer.testing import CliRunner

from questmaps.cli import app
from questmaps.errors import InputError
from questmaps.io.scene_folder import write_scene
from questmaps.segment.evaluate import evaluate_segmenter, scene_tags
from questmaps.segment.geometric.segmenter import GeometricSegmenter
from questmaps.segment.gt import GTSegmenter
from questmaps.segment.types import Segmentation


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Three scanned two-room houses: two in the test split (one marked held-out), one in train."""
    root = tmp_path_factory.mktemp("scenes")
    rows = []
    for seed, split, held in ((0, "test", False), (1, "test", True), (2, "train", False)):
        scene = two_room_scene(points_target=60_000, seed=seed, threads=1)
        write_scene(scene, root / scene.scene_id)
        rows.append(
            {"scene_id": scene.scene_id, "seed": seed, "split": split, "heldout_style": held,
             "heldout_style_name": "curved_walls" if held else ""}
        )
    pd.DataFrame(rows).to_parquet(root / "scenes.parquet")
    return root


def _gt_fn():
    """segment_fn answering with the GT: every fixture scene is the same two-room house."""
    house = two_room_house()
    return GTSegmenter(rooms=house.rooms, transitions=house.transitions).segment


def test_ground_truth_segmenter_scores_perfectly(dataset, tmp_path):
    out = tmp_path / "m.json"
    res = evaluate_segmenter(segment_fn=_gt_fn(), scenes_dir=dataset, out_metrics=out, name="gt")
    assert res["n_scenes"] == 2 and res["n_levels"] == 2  # the train scene is left out
    assert res["room_ap50"] == pytest.approx(1.0) and res["transition_ap50"] == pytest.approx(1.0)
    assert res["room_f1"] == pytest.approx(1.0)
    assert json.loads(out.read_text())["room_ap50"] == pytest.approx(1.0)
    assert set(res["heldout"]) == {"in_distribution", "curved_walls"}
    assert res["heldout"]["curved_walls"]["n_scenes"] == 1
    assert res["transition_recall_by_kind"]["lintel"]["recall"] == pytest.approx(1.0)


def test_operating_threshold_keeps_low_scores_for_ap_only(dataset, tmp_path):
    import dataclasses

    from questmaps.segment.types import RoomInstance

    gt_fn = _gt_fn()

    def with_extras(raster):
        """The GT rooms at score 1, plus one misplaced room at 0.2 that covers the first GT room."""
        seg = gt_fn(raster)
        bogus = seg.rooms[0].mask.copy()
        bogus[:, : bogus.shape[1] // 2] = False
        extra = RoomInstance(room_id=99, level=seg.level, mask=bogus, polygon=seg.rooms[0].polygon, score=0.2)
        return dataclasses.replace(seg, rooms=[*seg.rooms, extra])

    every = evaluate_segmenter(segment_fn=with_extras, scenes_dir=dataset, out_metrics=tmp_path / "a.json")
    kept = evaluate_segmenter(segment_fn=with_extras, scenes_dir=dataset, out_metrics=tmp_path / "b.json",
                              operating_threshold=0.5, out_dir=tmp_path / "pics")
    # AP ranks the low-score room after every true one either way: still 1
    assert every["room_ap50"] == pytest.approx(1.0) and kept["room_ap50"] == pytest.approx(1.0)
    # P/R/F1 count it only without an operating threshold
    assert every["room_precision"] < 1.0 and kept["room_precision"] == pytest.approx(1.0)
    assert kept["room_ap50_operating"] == pytest.approx(1.0) and kept["room_pred_operating"] == kept["room_gt"]
    assert kept["room_pred"] == kept["room_gt"] + 2 and kept["operating_threshold"] == 0.5
    assert list(pd.read_csv(tmp_path / "pics" / "per_scene.csv")["room_pred"]) == [2, 2]


def test_geometric_segmenter_on_scans_with_pictures(dataset, tmp_path):
    pics = tmp_path / "pics"
    res = evaluate_segmenter(
        segmenter=GeometricSegmenter(), scenes_dir=dataset, out_metrics=tmp_path / "g.json",
        out_dir=pics, split=None, name="geometric",
    )
    assert res["n_scenes"] == 3 and res["segmenter"] == "geometric"
    assert res["room_ap50"] > 0.9 and res["room_f1"] > 0.9
    assert sorted(p.name for p in pics.glob("*.png")) == [f"two_room_{i}_L0.png" for i in range(3)]
    table = pd.read_csv(pics / "per_scene.csv")
    assert list(table["room_gt"]) == [2, 2, 2]
    assert res["seconds_per_level"] > 0


def test_refused_levels_count_as_empty_predictions(dataset, tmp_path):
    def refuse(raster):
        raise InputError("nothing observed")

    res = evaluate_segmenter(segment_fn=refuse, scenes_dir=dataset, out_metrics=tmp_path / "r.json")
    assert res["room_ap50"] == 0.0 and res["n_failed_levels"] == 2
    assert res["failures"][0]["error"] == "nothing observed"


def test_wrong_grid_from_segmenter_is_an_error(dataset, tmp_path):
    from questmaps.raster.grid import GridSpec

    def wrong(raster):
        return Segmentation(grid=GridSpec(0, 0, 0.05, 3, 3), level=raster.level)

    with pytest.raises(InputError, match="grid"):
        evaluate_segmenter(segment_fn=wrong, scenes_dir=dataset, out_metrics=tmp_path / "w.json")
    assert not (tmp_path / "w.json").exists()


def test_bad_scene_folders(dataset, tmp_path):
    seg = GeometricSegmenter()
    with pytest.raises(InputError, match="not found"):
        evaluate_segmenter(segmenter=seg, scenes_dir=tmp_path / "nope", out_metrics=tmp_path / "x.json")
    with pytest.raises(InputError, match="no scene in split"):
        evaluate_segmenter(segmenter=seg, scenes_dir=dataset, out_metrics=tmp_path / "x.json", split="val")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no scene folders"):
        evaluate_segmenter(segmenter=seg, scenes_dir=tmp_path / "empty", out_metrics=tmp_path / "x.json")
    with pytest.raises(ValueError, match="exactly one"):
        evaluate_segmenter(scenes_dir=dataset, out_metrics=tmp_path / "x.json")


def test_scene_tags_from_generator_metadata():
    scene = two_room_scene(points_target=2_000, seed=0, threads=1)
    scene.meta = {
        "style": {"wall_style": "curved", "footprint": "L", "building": "office", "open_plan": 0.3,
                  "rotation_deg": 30.0},
        "unscanned_rooms": [1],
        "ceiling_hole_discs": [],
    }
    tags = scene_tags(scene)
    assert {"wall_style:curved", "footprint:L", "building:office", "open_plan", "rotated",
            "unscanned_room"} <= set(tags)
    assert "ceiling_holes" not in tags and "closed_doors" not in tags


def test_cli_evaluate_segmenter(dataset, tmp_path):
    out = tmp_path / "metrics" / "geo.json"
    runner = CliRunner()
    res = runner.invoke(app, ["evaluate-segmenter", str(dataset), "--segmenter", "geometric", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["n_scenes"] == 2
    bad = runner.invoke(app, ["evaluate-segmenter", str(tmp_path / "missing"), "--segmenter", "geometric",
                                "--out", str(out)])
    assert bad.exit_code == 2 and "not found" in bad.output
    params = tmp_path / "p.yaml"
    params.write_text("segmenter:\n  geometric:\n    wall_gap: 0.3\n")
    typo = runner.invoke(
        app, ["evaluate-segmenter", str(dataset), "--out", str(out), "--params", str(params)]
    )
    assert typo.exit_code == 2 and "segmenter.geometric.wall_gap" in typo.output and "p.yaml" in typo.output


def test_visible_transition_scores_ignore_hidden_doorways():
    import numpy as np
    from shapely.geometry import box

    from questmaps.metrics.segmentation import SceneMasks
    from questmaps.raster.grid import GridSpec
    from questmaps.segment.evaluate import visible_transition_metrics
    from questmaps.segment.types import TransitionInstance

    grid = GridSpec(0, 0, 0.1, 30, 10)

    def m(c0, c1):
        a = np.zeros(grid.shape, bool)
        a[2:6, c0:c1] = True
        return a

    gt = SceneMasks(grid=grid, transitions=[m(0, 5), m(10, 15)], transition_ids=[0, 1])
    kinds = [["door_open,lintel", "door_closed,lintel"]]
    pred = Segmentation(grid=grid, level=0, transitions=[
        TransitionInstance(0, 0, m(0, 5), box(0, 0, 1, 1), 0.9),    # the open door: a hit
        TransitionInstance(1, 0, m(10, 15), box(0, 0, 1, 1), 0.8),  # the closed door: ignored
        TransitionInstance(2, 0, m(20, 25), box(0, 0, 1, 1), 0.7),  # nothing there: a false positive
    ])
    v = visible_transition_metrics([gt], [pred], kinds)
    assert v["n_ignored_gt"] == 1 and v["transition_gt"] == 1 and v["transition_pred"] == 2
    assert v["transition_recall"] == 1.0 and v["transition_precision"] == 0.5
    assert v["transition_ap50"] == pytest.approx(1.0)  # the hit ranks first
    # counting the closed door, its hit counts too
    from questmaps.metrics.segmentation import prf1

    full = prf1([gt], [pred])
    assert full["transition_recall"] == 1.0 and full["transition_precision"] == pytest.approx(2 / 3)


def test_room_graph_edges_score_the_links_not_the_masks():
    import numpy as np
    from shapely.geometry import box

    from questmaps.metrics.segmentation import SceneMasks
    from questmaps.raster.grid import GridSpec
    from questmaps.segment.evaluate import room_graph_edges
    from questmaps.segment.types import RoomInstance, TransitionInstance

    grid = GridSpec(0, 0, 0.1, 40, 10)

    def cols(c0, c1, r0=0, r1=10):
        a = np.zeros(grid.shape, bool)
        a[r0:r1, c0:c1] = True
        return a

    # GT: rooms 10 | 11 | 12 | 13 in a row, doorways 10-11 and 11-12 and 12-13
    gt = SceneMasks(grid=grid, rooms=[cols(0, 10), cols(10, 20), cols(20, 30), cols(30, 40)],
                    room_ids=[10, 11, 12, 13])
    pairs = [(10, 11), (11, 12), (12, 13)]
    rooms = [RoomInstance(k, 0, cols(10 * k, 10 * k + 10), box(0, 0, 1, 1), 0.9) for k in range(3)]
    # room 13 is not found; predicted: a link 0-1 drawn off the GT doorway (its mask one cell wide,
    # linked by the rooms it touches), a wrong link 0-2, no link 1-2
    thin = cols(9, 11, 4, 5)
    pred = Segmentation(grid=grid, level=0, rooms=rooms, transitions=[
        TransitionInstance(0, 0, thin, box(0, 0, 1, 1), 0.9),
        TransitionInstance(1, 0, cols(0, 1, 0, 1), box(0, 0, 1, 1), 0.9, room_a=0, room_b=2),
    ])
    assert room_graph_edges(gt, pairs, pred) == (1, 2, 2)  # 12-13 left out: room 13 was not found
    perfect = Segmentation(grid=grid, level=0, rooms=rooms, transitions=[
        TransitionInstance(0, 0, thin, box(0, 0, 1, 1), 0.9, room_a=0, room_b=1),
        TransitionInstance(1, 0, thin, box(0, 0, 1, 1), 0.9, room_a=1, room_b=2),
    ])
    assert room_graph_edges(gt, pairs, perfect) == (2, 2, 2)


def test_room_graph_in_the_metrics(dataset, tmp_path):
    res = evaluate_segmenter(segment_fn=_gt_fn(), scenes_dir=dataset, out_metrics=tmp_path / "m.json")
    g = res["room_graph"]
    assert g["n_gt"] >= 2 and g["precision"] == pytest.approx(1.0) and g["recall"] == pytest.approx(1.0)


def test_levels_are_kept_as_encodings_and_counts_not_masks(dataset):
    """A large floor's few hundred full-size masks must not stay in memory until the summary: an
    evaluated level holds its instances run-length encoded, and no array of the grid's size."""
    import dataclasses

    import numpy as np

    from questmaps.io.scene_folder import read_scene
    from questmaps.raster.scenes import rasterize_scene
    from questmaps.segment.evaluate import evaluate_level, summarize

    scene = read_scene(next(p for p in sorted(dataset.iterdir()) if p.is_dir()))
    raster = rasterize_scene(scene)[0]
    rec, gt, kept = evaluate_level(_gt_fn(), raster, scene, scene_index=0, tags=["x"], heldout=None, name="gt",
                                   operating_threshold=None, iou=0.5, failures=[])
    assert gt.rooms and kept.rooms  # what the pictures draw is returned alongside
    cells = raster.grid.shape[0] * raster.grid.shape[1]

    def arrays(obj):
        if isinstance(obj, np.ndarray):
            yield obj
        elif dataclasses.is_dataclass(obj):
            for f in dataclasses.fields(obj):
                yield from arrays(getattr(obj, f.name))
        elif isinstance(obj, dict):
            for v in obj.values():
                yield from arrays(v)
        elif isinstance(obj, (list, tuple)):
            for v in obj:
                yield from arrays(v)

    assert all(a.size < cells for a in arrays(rec))
    assert len(rec.anns.gt_anns) == len(gt.rooms) + len(gt.transitions)
    m = summarize([rec], name="gt", split=None, n_scenes=1, operating_threshold=None, iou=0.5, failures=[])
    assert m["room_f1"] == 1.0 and m["room_graph"]["f1"] == 1.0
