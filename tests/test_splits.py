"""The train / tune / test split (dmtrack/splits.py) and its enforcement by `dmtrack train`."""
from __future__ import annotations

import json

import pytest

from dmtrack.splits import SPLITS, recording_split, seeds_of, split_of


def test_split_ranges_are_disjoint_and_exact():
    assert SPLITS == {"train": (0, 999), "tune": (1000, 1999), "test": (2000, 2999)}
    assert [split_of(s) for s in (0, 999, 1000, 1999, 2000, 2999)] == ["train", "train", "tune", "tune", "test", "test"]
    for bad in (-1, 3000, 1.5, True):
        with pytest.raises(ValueError):
            split_of(bad)
    assert seeds_of("test", 3, offset=5) == [2005, 2006, 2007]
    with pytest.raises(ValueError, match="do not fit"):
        seeds_of("tune", 2, offset=999)


def test_recording_split_reads_the_generator_meta(tmp_path):
    from companion.sim import generate_trajectories, get_preset

    gt = generate_trajectories(get_preset("hover", seed=2000, frames=5), tmp_path, 1)[0]
    assert json.loads((gt.parent.parent / "meta.json").read_text())["seed"] == 2000
    assert recording_split(gt.parent.parent) == "test"
    assert recording_split(tmp_path / "TUD-Stadtmitte") == "eval"
    assert recording_split(tmp_path) is None           # no meta.json: not a generated recording


@pytest.mark.parametrize("seed,split", [(2000, "test"), (1500, "tune")])
def test_train_cli_refuses_tune_and_test_recordings(tmp_path, capsys, seed, split):
    """A real dmtrack-sim recording with a held-out seed: exit 2, the recording and split named."""
    from companion.cli.main import main
    from companion.sim import generate_trajectories, get_preset

    data = tmp_path / "data"
    generate_trajectories(get_preset("nadir", seed=seed, frames=8), data, 1)
    rc = main(["train", "--data", f"sim:{data}", "--out", str(tmp_path / "m.pt"), "--epochs", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"nadir_{seed:06d}" in err and f"seed {seed} is in the {split} split" in err
    assert "Traceback" not in err and not (tmp_path / "m.pt").exists()


def test_train_data_refuses_unknown_and_out_of_range(tmp_path):
    from dmtrack.train.data import DataError, load_tracks
    from dmtrack.train.synthetic import write_recordings

    ok = write_recordings(tmp_path / "ok", n_seq=1, n_tracks=2, length=6)
    assert len(load_tracks([f"sim:{ok}"])[0]) == 2
    held = write_recordings(tmp_path / "held", n_seq=1, n_tracks=2, length=6, split="test")
    with pytest.raises(DataError, match="test split"):
        load_tracks([f"mot:{held}"])                   # passed as mot: it is still a generated recording
    meta = ok / "seq000" / "meta.json"
    meta.write_text(json.dumps({"generator": "companion.sim", "seed": 4000}))
    with pytest.raises(DataError, match="seq000.*in no split"):
        load_tracks([f"sim:{ok}"])
    meta.unlink()
    with pytest.raises(DataError, match="no meta.json"):
        load_tracks([f"sim:{ok}"])
    assert len(load_tracks([f"mot:{ok}"])[0]) == 2     # a plain MOT folder (no generator meta) is allowed
