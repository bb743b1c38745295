"""The VisDrone-MOT protocol on hand-built files (tests/fixtures/formats/visdrone).

seqA (3 frames): an ignored region (category 0) at [100,200)x[100,200) in every frame and an
"others" box (category 11) at [300,400)x[0,100) in frame 2.
  gt   car 1 at [0,10)x[0,10) frames 1-3; car 2 inside the ignored region (dropped);
       id 3 pedestrian frames 1-2, van frame 3 (split into two ids); id 4 "people" (not evaluated)
  res  car 1 on gt car 1 frames 1-3 (TP x3) and frame 4 (after the last gt frame: dropped);
       car 5 inside the ignored region (dropped); car 6 inside the category-11 box (dropped);
       7 pedestrian frames 1-2 + van frame 3 on gt 3 (TP x3, no id switch across classes);
       car 8 far away in frame 2 (FP); bus 9 (no bus gt in seqA: not scored); people 10 (not evaluated)
seqB (2 frames): one car, no result file -> FN x2.
All matched boxes are identical to their gt (IoU 1).
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from companion.cli import eval as eval_cli
from dmtrack.eval import evaluate, evaluate_visdrone
from dmtrack.eval.visdrone import drop_ignored, masked_fraction, split_ids_by_category
from dmtrack.formats import FrameTable, read_visdrone

ROOT = Path(__file__).parent / "fixtures" / "formats" / "visdrone"


@pytest.fixture(scope="module")
def result():
    return evaluate_visdrone(ROOT, ROOT / "results")


def test_combined_sums_counts_over_sequence_and_class(result):
    c = result.combined
    # seqA: car 3 gt / 3 TP / 1 FP; pedestrian 2 / 2; van 1 / 1.  seqB: car 2 gt, 2 FN.
    assert (c["GT_Dets"], c["TP"], c["FP"], c["FN"], c["IDSW"]) == (8, 6, 1, 2, 0)
    assert c["MOTA"] == pytest.approx(100 * (1 - (2 + 1 + 0) / 8))  # 62.5, from the sums
    assert (c["IDTP"], c["IDFP"], c["IDFN"]) == (6, 1, 2)
    assert c["IDF1"] == pytest.approx(100 * 2 * 6 / (2 * 6 + 1 + 2))  # 80
    # HOTA over all sequence x class pieces: DetA = 6 / (6 + 2 + 1), every TP perfectly associated
    assert c["DetA"] == pytest.approx(100 * 6 / 9) and c["AssA"] == pytest.approx(100.0)
    assert c["HOTA"] == pytest.approx(100 * np.sqrt(6 / 9))
    # gt ids: seqA car 1, pedestrian 3a, van 3b; seqB car 1 (car 2 was wholly in the ignored region)
    assert c["GT_IDs"] == 4


def test_per_sequence_and_per_class(result):
    a, b = result.sequences["seqA"], result.sequences["seqB"]
    assert a["MOTA"] == pytest.approx(100 * (1 - 1 / 6)) and a["IDF1"] == pytest.approx(100 * 12 / 13)
    assert (b["FN"], b["MOTA"], b["IDF1"]) == (2, 0.0, 0.0)
    assert list(result.per_class) == ["car", "pedestrian", "van"]  # no bus gt anywhere: not scored
    car = result.per_class["car"]
    assert (car["GT_Dets"], car["TP"], car["FP"], car["FN"]) == (5, 3, 1, 2)
    assert car["MOTA"] == pytest.approx(40.0)
    assert result.per_class["pedestrian"]["MOTA"] == result.per_class["van"]["MOTA"] == 100.0
    # summing before dividing is not the mean of the per-class (80) or per-sequence (41.7) MOTAs
    assert result.combined["MOTA"] != pytest.approx(np.mean([r["MOTA"] for r in result.per_class.values()]))
    assert result.info["seqA"]["classes"] == ["car", "pedestrian", "van"]


def test_ignored_region_removes_boxes():
    gt = read_visdrone(ROOT / "annotations" / "seqA.txt")
    ignore = gt.select(np.isin(gt.cls, (0, 11)))
    cars = gt.select(gt.cls == 4)
    kept = drop_ignored(cars, ignore)
    assert sorted(set(kept.id.tolist())) == [1]  # car 2 at [120,140)^2 lies inside [100,200)^2
    res = read_visdrone(ROOT / "results" / "seqA.txt")
    kept_res = drop_ignored(res, ignore)
    assert 5 not in kept_res.id and 6 not in kept_res.id  # category-0 and category-11 regions
    assert 1 in kept_res.id and 8 in kept_res.id


def test_masked_fraction_uses_the_union_of_regions():
    boxes = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [0, 0, 0, 5]], float)
    # two overlapping regions: their overlap must not be counted twice
    regions = np.array([[0, 0, 10, 5], [0, 0, 5, 10]], float)
    np.testing.assert_allclose(masked_fraction(boxes, regions), [0.75, 0.25, 0.0])
    np.testing.assert_allclose(masked_fraction(boxes[:1], np.array([[0, 0, 10, 10], [2, 2, 4, 4]])), [1.0])
    # threshold: exactly half inside is dropped (>= 50 %), just under half is kept
    table = FrameTable(frame=[1, 1], id=[1, 2], xyxy=[[0, 0, 10, 10], [0.01, 0, 10.01, 10]], score=[1, 1], cls=[4, 4])
    ignore = FrameTable(frame=[1], id=[0], xyxy=[[-5, -5, 5, 20]], score=[0], cls=[0])
    assert drop_ignored(table, ignore).id.tolist() == [2]


def test_category_change_splits_the_id():
    gt = FrameTable(frame=[1, 2, 3, 1], id=[3, 3, 3, 9], xyxy=np.zeros((4, 4)), score=[1] * 4, cls=[1, 1, 5, 4])
    split = split_ids_by_category(gt)
    assert split.id[0] == split.id[1] != split.id[2]
    assert len(set(split.id.tolist())) == 3


def test_changing_class_in_the_result_costs_a_fp_and_a_fn(tmp_path):
    # gt id 3 is a pedestrian in frames 1-2, a van in frame 3; the tracker says pedestrian throughout
    (tmp_path / "s.txt").write_text("".join(f"{f},3,50,0,10,20,1,{c},0,0\n" for f, c in ((1, 1), (2, 1), (3, 5))))
    (tmp_path / "r.txt").write_text("".join(f"{f},7,50,0,10,20,0.9,1,-1,-1\n" for f in (1, 2, 3)))
    r = evaluate(tmp_path / "s.txt", tmp_path / "r.txt", "visdrone")
    assert (r.combined["TP"], r.combined["FP"], r.combined["FN"]) == (2, 1, 1)
    assert r.per_class["van"]["FN"] == 1 and r.per_class["pedestrian"]["FP"] == 1


def test_missing_result_file_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="dmtrack.eval"):
        evaluate_visdrone(ROOT / "annotations", ROOT / "results")
    assert any("seqB" in r.getMessage() and "empty result" in r.getMessage() for r in caplog.records)


def test_cli_visdrone(capsys):
    parser = argparse.ArgumentParser()
    eval_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["eval", "--gt", str(ROOT), "--res", str(ROOT / "results"), "--format", "visdrone"])
    assert eval_cli.run(args) == 0
    out = capsys.readouterr().out
    assert "seqA" in out and "[car]" in out and "COMBINED" in out and "62.50" in out
    args.json = True
    eval_cli.run(args)
    data = json.loads(capsys.readouterr().out)
    assert data["protocol"] == "visdrone" and data["combined"]["FN"] == 2
