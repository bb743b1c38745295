from pathlib import Path

import pytest

from dmtrack import ConfigError, TrackerConfig, load_tracker_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_shipped_yaml_equals_the_dataclass_defaults():
    assert load_tracker_config(CONFIGS / "tracker.yaml") == TrackerConfig()


def test_overrides_win_and_none_is_ignored(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("tracker:\n  frame_rate: 25\n  assoc: iou\n")
    cfg = load_tracker_config(p, assoc="sigma", track_buffer=None)
    assert cfg.frame_rate == 25.0 and cfg.assoc == "sigma" and cfg.track_buffer == TrackerConfig().track_buffer


@pytest.mark.parametrize(
    "text, message",
    [
        ("high_scor: 0.5\n", r"t\.yaml: unknown field\(s\) high_scor"),
        ("high_score: high\n", r"t\.yaml: field 'high_score' must be float"),
        ("match_iou: 1.5\n", r"field 'match_iou' must be in \[0, 1\]"),
        ("motion: transformer\n", r"field 'motion' must be one of kalman, lstm, mamba, deform"),
        ("class_aware: 1\n", r"field 'class_aware' must be bool"),
        ("[1, 2]\n", "expected a mapping"),
        ("a: [\n", "not valid YAML"),
    ],
)
def test_bad_files_name_the_file_and_field(tmp_path, text, message):
    p = tmp_path / "t.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_tracker_config(p)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_tracker_config(tmp_path / "nope.yaml")
