import numpy as np
import pytest
from shapely.geometry import box

from questmaps.metrics.segmentation import (
    SceneMasks,
    coco_ap50,
    gt_masks,
    mask_iou,
    match_greedy,
    prf1,
    segmentation_metrics,
)
from questmaps.raster.grid import GridSpec
from questmaps.scene import RoomGT, TransitionGT
from questmaps.segment.polygons import polygon_to_mask
from questmaps.segment.types import RoomInstance, Segmentation, TransitionInstance

GRID = GridSpec(origin_x=0.0, origin_y=0.0, cell=0.1, width=80, height=60)
# 101 COCO recall thresholds; a perfect prefix covering half the GT gets 51 of them.
HALF_AP = 51 / 101


def _m(x0, y0, x1, y1) -> np.ndarray:
    return polygon_to_mask(box(x0, y0, x1, y1), GRID)


ROOM_A = _m(0.5, 0.5, 3.9, 5.5)
ROOM_B = _m(4.1, 0.5, 7.5, 5.5)
DOOR = _m(3.9, 2.0, 4.1, 3.0)


def _gt(rooms=(ROOM_A, ROOM_B), doors=(DOOR,)) -> SceneMasks:
    return SceneMasks(grid=GRID, rooms=list(rooms), transitions=list(doors))


def _pred(rooms=(), doors=()) -> Segmentation:
    """rooms / doors: (mask, score) pairs."""
    return Segmentation(
        grid=GRID,
        level=0,
        rooms=[RoomInstance(i, 0, m, box(0, 0, 1, 1), s) for i, (m, s) in enumerate(rooms)],
        transitions=[TransitionInstance(i, 0, m, box(0, 0, 1, 1), s) for i, (m, s) in enumerate(doors)],
    )


def test_perfect_predictions_score_one():
    res = segmentation_metrics([_gt()], [_pred([(ROOM_A, 0.9), (ROOM_B, 0.8)], [(DOOR, 0.7)])])
    assert res["room_ap50"] == pytest.approx(1.0)
    assert res["transition_ap50"] == pytest.approx(1.0)
    assert res["room_f1"] == pytest.approx(1.0)
    assert res["transition_f1"] == pytest.approx(1.0)
    assert (res["room_gt"], res["room_pred"], res["transition_gt"]) == (2, 2, 1)


def test_no_predictions_score_zero():
    res = segmentation_metrics([_gt()], [_pred()])
    assert res["room_ap50"] == 0.0 and res["transition_ap50"] == 0.0
    assert res["room_precision"] == 0.0 and res["room_recall"] == 0.0 and res["room_f1"] == 0.0


def test_half_the_rooms_found():
    res = coco_ap50([_gt()], [_pred([(ROOM_A, 0.9)])])
    assert res["room_ap50"] == pytest.approx(HALF_AP)
    pr = prf1([_gt()], [_pred([(ROOM_A, 0.9)])])
    assert pr["room_precision"] == 1.0 and pr["room_recall"] == 0.5
    assert pr["room_f1"] == pytest.approx(2 / 3)


def test_score_order_decides_ap_but_not_f1():
    junk = _m(0.5, 0.5, 7.5, 1.0)  # overlaps both rooms with IoU < 0.5
    fp_first = [(junk, 0.95), (ROOM_A, 0.9), (ROOM_B, 0.8)]
    fp_last = [(junk, 0.1), (ROOM_A, 0.9), (ROOM_B, 0.8)]
    ap_first = coco_ap50([_gt()], [_pred(fp_first)])["room_ap50"]
    ap_last = coco_ap50([_gt()], [_pred(fp_last)])["room_ap50"]
    # A false positive ranked first caps interpolated precision at 2/3 for every recall level.
    assert ap_first == pytest.approx(2 / 3)
    assert ap_last == pytest.approx(1.0)
    f_first = prf1([_gt()], [_pred(fp_first)])["room_f1"]
    assert f_first == pytest.approx(prf1([_gt()], [_pred(fp_last)])["room_f1"])
    assert f_first == pytest.approx(2 * (2 / 3) * 1 / (2 / 3 + 1))


def test_ranking_is_across_scenes():
    # Scene 1: a confident false positive; scene 2: a confident true positive ranked below it.
    gt = [_gt(rooms=[ROOM_A], doors=[]), _gt(rooms=[ROOM_B], doors=[])]
    pred = [_pred([(ROOM_B, 0.9)]), _pred([(ROOM_B, 0.5)])]
    ap = coco_ap50(gt, pred)["room_ap50"]
    # Precision at recall 0.5 is 1/2 (FP ranked first), recall 1 is never reached.
    assert ap == pytest.approx(51 / 101 * 0.5)
    pred_swapped = [_pred([(ROOM_B, 0.5)]), _pred([(ROOM_B, 0.9)])]
    assert coco_ap50(gt, pred_swapped)["room_ap50"] == pytest.approx(HALF_AP)


def test_iou_threshold_is_one_half():
    # A prediction covering the room plus 60 % more area: IoU 0.625 -> match; 120 % -> 0.45 -> miss.
    a = _m(0.0, 0.0, 2.0, 1.0)
    ok = _m(0.0, 0.0, 3.2, 1.0)
    bad = _m(0.0, 0.0, 4.4, 1.0)
    gt = [_gt(rooms=[a], doors=[])]
    assert coco_ap50(gt, [_pred([(ok, 0.5)])])["room_ap50"] == pytest.approx(1.0)
    assert coco_ap50(gt, [_pred([(bad, 0.5)])])["room_ap50"] == 0.0
    assert prf1(gt, [_pred([(ok, 0.5)])])["room_tp"] == 1
    assert prf1(gt, [_pred([(bad, 0.5)])])["room_tp"] == 0


def test_empty_gt_category_is_undefined_not_zero():
    res = segmentation_metrics([_gt(doors=[])], [_pred([(ROOM_A, 0.9), (ROOM_B, 0.9)], [(DOOR, 0.5)])])
    assert res["transition_ap50"] is None
    assert res["transition_recall"] is None and res["transition_f1"] is None
    assert res["room_ap50"] == pytest.approx(1.0)


def test_no_scenes_at_all():
    res = segmentation_metrics([], [])
    assert res["n_images"] == 0
    assert res["room_ap50"] is None and res["room_f1"] is None


def test_empty_prediction_masks_are_ignored():
    empty = np.zeros(GRID.shape, bool)
    res = segmentation_metrics([_gt()], [_pred([(ROOM_A, 0.9), (ROOM_B, 0.9), (empty, 0.99)])])
    assert res["room_pred"] == 2 and res["room_ap50"] == pytest.approx(1.0)
    assert res["room_precision"] == 1.0


def test_mismatched_inputs_raise():
    with pytest.raises(ValueError, match="ground-truth scenes"):
        coco_ap50([_gt()], [])
    other = GridSpec(0.0, 0.0, 0.1, 10, 10)
    bad = Segmentation(grid=other, level=0)
    with pytest.raises(ValueError, match="grid"):
        prf1([_gt()], [bad])
    with pytest.raises(ValueError, match="average"):
        prf1([_gt()], [_pred()], average="macro")


def test_scene_average_differs_from_micro():
    # Scene 1: 1 GT found of 1; scene 2: 0 found of 3 -> scene recall 0.5, micro recall 0.25.
    r = [_m(0, 0, 2, 2), _m(2.5, 0, 4.5, 2), _m(5, 0, 7, 2)]
    gt = [_gt(rooms=[ROOM_A], doors=[]), _gt(rooms=r, doors=[])]
    pred = [_pred([(ROOM_A, 1.0)]), _pred()]
    assert prf1(gt, pred)["room_recall"] == pytest.approx(0.5)
    assert prf1(gt, pred, average="micro")["room_recall"] == pytest.approx(0.25)
    assert prf1(gt, pred, average="micro")["room_precision"] == pytest.approx(1.0)


def test_greedy_matching_is_one_to_one_best_first():
    iou = np.array([[0.9, 0.6], [0.8, 0.55]])
    assert match_greedy(iou) == [(0, 0), (1, 1)]
    assert match_greedy(np.array([[0.5]])) == []  # strictly above the threshold
    assert match_greedy(np.zeros((0, 3))) == []


def test_mask_iou_matches_hand_count():
    a = _m(0, 0, 1, 1)  # 100 cells
    b = _m(0.5, 0, 1.5, 1)  # 100 cells, 50 shared
    assert mask_iou([a], [b])[0, 0] == pytest.approx(50 / 150)
    assert mask_iou([], [b]).shape == (0, 1)


def test_mask_iou_matrix_matches_pairwise_counts_and_empty_masks_score_zero():
    rng = np.random.default_rng(3)
    masks = []
    for _ in range(9):
        m = np.zeros((40, 37), bool)
        y, x = rng.integers(0, 30, 2)
        m[y:y + rng.integers(1, 15), x:x + rng.integers(1, 15)] = True
        masks.append(m)
    masks.append(np.zeros((40, 37), bool))
    a, b = masks[:6], masks[4:]
    iou = mask_iou(a, b)
    assert iou.shape == (6, 6) and iou.dtype == np.float64
    for i, ma in enumerate(a):
        for j, mb in enumerate(b):
            union = (ma | mb).sum()
            want = (ma & mb).sum() / union if union else 0.0
            assert iou[i, j] == pytest.approx(want)


def test_gt_masks_keep_one_level_and_drop_off_grid_polygons():
    rooms = [
        RoomGT(0, 0, "bedroom", box(0.5, 0.5, 3.9, 5.5)),
        RoomGT(1, 1, "kitchen", box(0.5, 0.5, 3.9, 5.5)),
        RoomGT(2, 0, "closet", box(100, 100, 101, 101)),
    ]
    doors = [TransitionGT(5, 0, box(3.9, 2.0, 4.1, 3.0), 0, 2)]
    g = gt_masks(rooms, doors, GRID, level=0, scene_id="s")
    assert g.room_ids == [0] and g.transition_ids == [5]
    assert np.array_equal(g.rooms[0], ROOM_A)
    assert gt_masks(rooms, doors, GRID, level=1).transitions == []
