"""MOT evaluation: metrics on tiny sequences computed by hand, MOTChallenge preprocessing and
layouts, agreement with TrackEval's own pipeline, the real MOT15 TUD pair, and `dmtrack eval`."""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from companion.cli import eval as eval_cli
from companion.cli.errors import CliError
from dmtrack.eval import EvalError, evaluate, evaluate_mot

A = (0, 0, 10, 20)      # x, y, w, h of gt 1's box (every frame)
B = (100, 0, 10, 20)    # gt 2's box
FAR = (500, 500, 10, 10)


def _mot(path: Path, rows) -> Path:
    """Write MOT15-style rows (frame, id, (x, y, w, h)[, conf]) as 10-column lines."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for frame, tid, (x, y, w, h), *conf in rows:
        lines.append(f"{frame},{tid},{x},{y},{w},{h},{conf[0] if conf else 1},-1,-1,-1")
    path.write_text("\n".join(lines) + "\n")
    return path


def _two_ids(tmp_path: Path):
    """2 gt ids over 4 frames; the result follows gt 1 with id 10 throughout, gt 2 with id 20 in
    frames 1-2 and id 21 in frames 3-4 (one id switch), and has one false positive (id 30, frame 2)."""
    gt = [(f, 1, A) for f in range(1, 5)] + [(f, 2, B) for f in range(1, 5)]
    res = [(f, 10, A) for f in range(1, 5)] + [(1, 20, B), (2, 20, B), (3, 21, B), (4, 21, B), (2, 30, FAR)]
    return _mot(tmp_path / "gt.txt", gt), _mot(tmp_path / "res.txt", res)


def test_hand_computed_metrics_one_switch_one_fp(tmp_path):
    gt, res = _two_ids(tmp_path)
    c = evaluate_mot(gt, res).combined
    # CLEAR: 8 gt boxes all matched (TP 8, FN 0), FP 1, IDSW 1 (gt 2: 20 -> 21 at frame 3)
    assert (c["TP"], c["FN"], c["FP"], c["IDSW"], c["Frag"]) == (8, 0, 1, 1, 0)
    assert c["MOTA"] == pytest.approx(100 * (1 - (0 + 1 + 1) / 8))  # 75 %
    assert c["MOTP"] == pytest.approx(100.0)
    # Identity: best one-to-one id map gt1<->10 (4), gt2<->20 (2): IDTP 6; 9 result boxes -> IDFP 3; IDFN 8 - 6 = 2
    assert (c["IDTP"], c["IDFP"], c["IDFN"]) == (6, 3, 2)
    assert c["IDF1"] == pytest.approx(100 * 2 * 6 / (2 * 6 + 3 + 2))  # 70.588 %
    assert c["IDP"] == pytest.approx(100 * 6 / 9) and c["IDR"] == pytest.approx(100 * 6 / 8)
    # HOTA (all IoU 1, so every alpha alike): DetA = 8 / (8 + 0 + 1); AssA = (4 * 1 + 2 * 2/4 + 2 * 2/4) / 8
    assert c["DetA"] == pytest.approx(100 * 8 / 9)
    assert c["AssA"] == pytest.approx(100 * 0.75)
    assert c["HOTA"] == pytest.approx(100 * np.sqrt(8 / 9 * 0.75))
    assert (c["MT"], c["ML"], c["GT_IDs"], c["IDs"], c["Frames"]) == (2, 0, 2, 4, 4)


def test_empty_and_missing_results(tmp_path, caplog):
    gt, _ = _two_ids(tmp_path)
    (tmp_path / "empty.txt").write_text("")
    c = evaluate_mot(gt, tmp_path / "empty.txt").combined
    assert (c["FN"], c["FP"], c["MOTA"], c["IDF1"], c["ML"]) == (8, 0, 0.0, 0.0, 2)
    with caplog.at_level(logging.WARNING, logger="dmtrack.eval"):
        c2 = evaluate_mot(gt, tmp_path / "nowhere").combined
    assert c2["FN"] == 8 and any("empty result" in r.getMessage() for r in caplog.records)


def test_zero_marked_gt_is_not_scored(tmp_path):
    gt = _mot(tmp_path / "gt.txt", [(1, 1, A, 1), (2, 1, A, 1), (1, 2, B, 0), (2, 2, B, 0)])
    res = _mot(tmp_path / "res.txt", [(1, 10, A), (2, 10, A)])
    c = evaluate_mot(gt, res).combined
    assert (c["GT_Dets"], c["TP"], c["FN"], c["FP"], c["MOTA"]) == (2, 2, 0, 0, 100.0)


def _mot17(path: Path, rows) -> Path:
    """rows (frame, id, (x, y, w, h), conf, cls) as 9-column MOT16/17 gt lines (visibility 1)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{f},{i},{x},{y},{w},{h},{conf},{cls},1\n" for f, i, (x, y, w, h), conf, cls in rows))
    return path


def test_mot17_distractors_and_classes(tmp_path):
    # frame 1: a pedestrian (A), a static person (class 7, distractor) at B, a car (class 3) at FAR.
    gt = _mot17(tmp_path / "gt.txt", [(1, 1, A, 1, 1), (1, 2, B, 0, 7), (1, 3, FAR, 0, 3)])
    res = _mot(tmp_path / "res.txt", [(1, 10, A), (1, 11, B), (1, 12, FAR)])
    c = evaluate_mot(gt, res).combined
    # 11 lies on a distractor: removed; 12 lies on a car: not removed, not a pedestrian -> FP
    assert (c["GT_Dets"], c["TP"], c["FP"], c["FN"], c["Dets"]) == (1, 1, 1, 0, 2)
    assert c["MOTA"] == pytest.approx(0.0)


def test_duplicate_id_in_a_frame(tmp_path):
    gt, _ = _two_ids(tmp_path)
    res = _mot(tmp_path / "dup.txt", [(1, 10, A), (1, 10, B)])
    with pytest.raises(EvalError, match="frame 1 has id 10 2 times"):
        evaluate_mot(gt, res)


def test_folder_layout_seqinfo_and_combined(tmp_path, caplog):
    gt1, res1 = _two_ids(tmp_path / "one")
    gt_root, res_root = tmp_path / "GT", tmp_path / "RES"
    # seq "alpha": GT/alpha/gt/gt.txt + GT/alpha/seqinfo.ini (6 frames); seq "beta": GT/beta/gt.txt, no result
    (gt_root / "alpha" / "gt").mkdir(parents=True)
    (gt_root / "alpha" / "gt" / "gt.txt").write_text(gt1.read_text())
    (gt_root / "alpha" / "seqinfo.ini").write_text("[Sequence]\nname=alpha\nframeRate=25\nseqLength=6\n")
    _mot(gt_root / "beta" / "gt.txt", [(1, 1, A), (2, 1, A)])
    res_root.mkdir()
    (res_root / "alpha.txt").write_text(res1.read_text())
    (res_root / "stray.txt").write_text("")
    with caplog.at_level(logging.WARNING, logger="dmtrack.eval"):
        r = evaluate_mot(gt_root, res_root)
    assert list(r.sequences) == ["alpha", "beta"]
    assert r.info["alpha"]["num_frames"] == 6 and r.info["alpha"]["frame_rate"] == 25.0
    assert r.sequences["alpha"]["Frames"] == 6 and r.sequences["beta"]["FN"] == 2
    c = r.combined
    assert (c["FN"], c["FP"], c["IDSW"], c["GT_Dets"]) == (2, 1, 1, 10)
    assert c["MOTA"] == pytest.approx(100 * (1 - (2 + 1 + 1) / 10))  # summed, not averaged
    messages = " ".join(rec.getMessage() for rec in caplog.records)
    assert "beta" in messages and "stray" in messages
    # a single-sequence folder (one that holds gt/gt.txt itself) is named after the folder
    assert list(evaluate_mot(gt_root / "alpha", res_root).sequences) == ["alpha"]


def test_result_file_with_several_sequences_is_an_error(tmp_path):
    _mot(tmp_path / "GT" / "a" / "gt.txt", [(1, 1, A)])
    _mot(tmp_path / "GT" / "b" / "gt.txt", [(1, 1, A)])
    res = _mot(tmp_path / "res.txt", [(1, 1, A)])
    with pytest.raises(EvalError, match="one result file"):
        evaluate_mot(tmp_path / "GT", res)


def test_rows_past_seq_length_are_dropped(tmp_path):
    _mot(tmp_path / "GT" / "s" / "gt" / "gt.txt", [(1, 1, A), (2, 1, A)])
    (tmp_path / "GT" / "s" / "seqinfo.ini").write_text("[Sequence]\nseqLength=2\n")
    res = _mot(tmp_path / "RES" / "s.txt", [(1, 1, A), (2, 1, A), (3, 1, A)])
    c = evaluate(tmp_path / "GT", res.parent).combined
    assert (c["FP"], c["TP"], c["Frames"]) == (0, 2, 2)


def test_bad_seqinfo(tmp_path):
    _mot(tmp_path / "s" / "gt" / "gt.txt", [(1, 1, A)])
    (tmp_path / "s" / "seqinfo.ini").write_text("[Sequence]\nseqLength=many\n")
    with pytest.raises(EvalError, match="seqinfo.ini: field seqLength 'many' is not a number"):
        evaluate_mot(tmp_path / "s", tmp_path / "res")


def test_unknown_protocol():
    with pytest.raises(ValueError, match="valid: mot, visdrone"):
        evaluate("gt", "res", "kitti")


def test_same_numbers_as_trackeval_pipeline(tmp_path):
    """Random MOT17-style gt (classes, zero marks, distractors) scored here and by TrackEval's own
    MotChallenge2DBox dataset + Evaluator: every summary field must agree."""
    trackeval = pytest.importorskip("trackeval")
    rng = np.random.default_rng(3)
    gt_rows, res_rows, n_frames = [], [], 30
    for obj in range(1, 9):
        cls = [1, 1, 1, 1, 7, 2, 3, 8][obj - 1]
        x, y = rng.uniform(0, 300, 2)
        for f in range(1, n_frames + 1):
            x, y = x + rng.normal(0, 3), y + rng.normal(0, 3)
            conf = 0 if cls != 1 else int(rng.random() > 0.1)
            gt_rows.append((f, obj, (round(x, 2), round(y, 2), 40, 80), conf, cls))
            if rng.random() < 0.85:
                tid = obj + (100 if f > 15 and obj % 3 == 0 else 0)
                res_rows.append((f, tid, (round(x + rng.normal(0, 4), 2), round(y + rng.normal(0, 4), 2), 40, 80)))
        res_rows.append((int(rng.integers(1, n_frames + 1)), 500 + obj, (900, 900, 30, 30)))
    seq = "SEQ-01"
    gt_dir = tmp_path / "gt" / "MOT17-train" / seq
    _mot17(gt_dir / "gt" / "gt.txt", gt_rows)
    (gt_dir / "seqinfo.ini").write_text(f"[Sequence]\nname={seq}\nseqLength={n_frames}\n")
    (tmp_path / "gt" / "seqmaps").mkdir()
    (tmp_path / "gt" / "seqmaps" / "MOT17-train.txt").write_text(f"name\n{seq}\n")
    _mot(tmp_path / "trk" / "MOT17-train" / "mine" / "data" / f"{seq}.txt", res_rows)

    ours = evaluate_mot(tmp_path / "gt" / "MOT17-train", tmp_path / "trk" / "MOT17-train" / "mine" / "data").combined
    quiet = {"PRINT_CONFIG": False}
    with contextlib.redirect_stdout(io.StringIO()):
        evaluator = trackeval.Evaluator({**quiet, "PRINT_RESULTS": False, "OUTPUT_SUMMARY": False,
                                         "OUTPUT_DETAILED": False, "PLOT_CURVES": False, "USE_PARALLEL": False,
                                         "TIME_PROGRESS": False, "DISPLAY_LESS_PROGRESS": True})
        dataset = trackeval.datasets.MotChallenge2DBox({
            **quiet, "GT_FOLDER": str(tmp_path / "gt"), "TRACKERS_FOLDER": str(tmp_path / "trk"),
            "BENCHMARK": "MOT17", "SPLIT_TO_EVAL": "train", "TRACKERS_TO_EVAL": ["mine"],
            "SEQMAP_FOLDER": str(tmp_path / "gt" / "seqmaps")})
        metric_list = [trackeval.metrics.HOTA(quiet), trackeval.metrics.CLEAR(quiet), trackeval.metrics.Identity(quiet)]
        out, _ = evaluator.evaluate([dataset], metric_list)
    theirs = out["MotChallenge2DBox"]["mine"][seq]["pedestrian"]
    for key, (metric, fld) in {"HOTA": ("HOTA", "HOTA"), "AssA": ("HOTA", "AssA"), "MOTA": ("CLEAR", "MOTA"),
                               "MOTP": ("CLEAR", "MOTP"), "IDF1": ("Identity", "IDF1")}.items():
        assert ours[key] == pytest.approx(100 * np.mean(theirs[metric][fld]), abs=1e-9), key
    for key, fld in {"FP": "CLR_FP", "FN": "CLR_FN", "IDSW": "IDSW", "Frag": "Frag", "MT": "MT"}.items():
        assert ours[key] == theirs["CLEAR"][fld], key
    assert ours["FP"] > 0 and ours["IDSW"] > 0  # the case exercises what it should


# ---------------------------------------------------------------- real data (MOT15 TUD pair)

# motmetrics 1.4.0 on the same files: TUD-Campus MOTA 52.6 / IDF1 55.8, TUD-Stadtmitte 56.4 / 64.5.
# TrackEval (this wrapper) gives Campus 52.646 / 55.766, Stadtmitte 56.401 / 64.462.
TUD = {"TUD-Campus": (52.6, 55.8, 13, 150, 7), "TUD-Stadtmitte": (56.4, 64.5, 45, 452, 7)}


@pytest.mark.parametrize("seq", sorted(TUD))
def test_real_mot15_tud_reference_results(shared_data, seq):
    folder = shared_data / "mot15" / seq
    s = evaluate_mot(folder / "gt.txt", folder / "reference_result.txt").sequences[seq]
    mota, idf1, fp, fn, idsw = TUD[seq]
    assert abs(s["MOTA"] - mota) < 1.0 and abs(s["IDF1"] - idf1) < 1.0
    assert (s["FP"], s["FN"], s["IDSW"]) == (fp, fn, idsw)
    assert 30 < s["HOTA"] < 50


# ---------------------------------------------------------------- command line

def _cli(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="dmtrack")
    sub = parser.add_subparsers(dest="command", required=True)
    eval_cli.add_parser(sub).set_defaults(_run=eval_cli.run)
    return parser.parse_args(["eval", *argv])


def test_cli_table_and_json(tmp_path, capsys):
    gt, res = _two_ids(tmp_path)
    assert eval_cli.run(_cli("--gt", str(gt), "--res", str(res))) == 0
    table = capsys.readouterr().out
    assert "COMBINED" in table and "MOTA" in table and "75.00" in table and "70.59" in table
    assert eval_cli.run(_cli("--gt", str(gt), "--res", str(res), "--json")) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["combined"]["IDSW"] == 1
    assert data["sequences"] == {tmp_path.name: data["combined"]}  # gt.txt is named after its folder


def test_cli_errors_are_cli_errors(tmp_path):
    with pytest.raises(CliError, match="does not exist"):
        eval_cli.run(_cli("--gt", str(tmp_path / "none"), "--res", str(tmp_path)))
    bad = tmp_path / "gt.txt"
    bad.write_text("1,1,0,0,10,10,1,-1,-1,-1\n1,1,zz,0,10,10,1,-1,-1,-1\n")
    with pytest.raises(CliError, match=r"gt.txt:2: field 3 \(x\) 'zz' is not a number"):
        eval_cli.run(_cli("--gt", str(bad), "--res", str(bad)))
