"""dmtrack-companion's detector settings: configs/detector.yaml by default, --detector-config FILE,
the ``detector:`` section of --config (a mapping; a string stays the detector spec), the flag
winning over the section, and errors naming the file and the field (``detector.onnx.layout``)."""
from __future__ import annotations

from pathlib import Path

import pytest

from companion.app_cli import CliError, build_parser, config_from_args, open_pipeline
from companion.detectors import DetectorConfig, load_detector_config
from companion.detectors.config import DEFAULT_CONFIG_PATH

ROOT = Path(__file__).resolve().parents[1]


def cfg_for(*argv: str):
    return config_from_args(build_parser().parse_args(["--demo", *argv]))


def test_default_file_is_configs_detector_yaml_and_documents_every_field():
    import dataclasses

    assert DEFAULT_CONFIG_PATH == ROOT / "configs" / "detector.yaml" and DEFAULT_CONFIG_PATH.is_file()
    assert load_detector_config(None) == load_detector_config(DEFAULT_CONFIG_PATH) == DetectorConfig()
    text = DEFAULT_CONFIG_PATH.read_text()
    for section in ("motion", "onnx", "dets"):
        block = text.split(f"\n{section}:", 1)[1]
        for f in dataclasses.fields(getattr(DetectorConfig(), section)):
            assert f"\n  {f.name}:" in block, f"configs/detector.yaml lacks {section}.{f.name}"
    assert cfg_for().detector_config is None          # open_pipeline then loads configs/detector.yaml


def test_detector_config_flag_section_and_precedence(tmp_path):
    d = tmp_path / "d.yaml"
    d.write_text("motion: {min_area: 50.0}\nonnx: {layout: yolov8}\n")
    cfg = cfg_for("--detector-config", str(d))
    assert cfg.detector_config.motion.min_area == 50.0 and cfg.detector_config.onnx.layout == "yolov8"
    assert cfg.detector_config.motion.gap == DetectorConfig().motion.gap        # the rest: defaults
    c = tmp_path / "c.yaml"
    c.write_text("detector:\n  motion: {min_area: 80.0, gap: 4}\n")
    cfg = cfg_for("--config", str(c), "--detector", "motion")
    assert cfg.detector_config.motion.min_area == 80.0 and cfg.detector_config.motion.gap == 4
    assert cfg.detector == "motion"
    # the section reaches the detector that is built
    camera, source, detector, link = open_pipeline(cfg)
    source.close()
    assert detector.detector.config.min_area == 80.0 and detector.detector.config.gap == 4
    # the flag wins over the section; a string `detector:` is the spec, as before
    assert cfg_for("--config", str(c), "--detector-config", str(d)).detector_config.motion.min_area == 50.0
    c.write_text(f"detector: dets:{ROOT / 'companion/data/demo/det.txt'}\ndetector_config: {d}\n")
    cfg = cfg_for("--config", str(c))
    assert cfg.detector.startswith("dets:") and cfg.detector_config.motion.min_area == 50.0


@pytest.mark.parametrize("text, words", [
    ("detector: {onnx: {layout: yolo9}}", r"c\.yaml: field 'detector\.onnx\.layout' must be one of auto"),
    ("detector: {onnx: {input_size: [100]}}", r"c\.yaml: field 'detector\.onnx\.input_size'"),
    ("detector: {onnx: {mean: [1, 2]}}", r"c\.yaml: field 'detector\.onnx\.mean'"),
    ("detector: {tracker: {}}", r"c\.yaml: unknown field\(s\) detector\.tracker"),
    ("detector: {motion: {typo: 1}}", r"c\.yaml: unknown field\(s\) detector\.motion\.typo"),
])
def test_section_errors_name_file_and_field(tmp_path, text, words):
    (tmp_path / "c.yaml").write_text(text + "\n")
    with pytest.raises(CliError, match=words):
        cfg_for("--config", str(tmp_path / "c.yaml"))


def test_missing_detector_config_file_is_named(tmp_path):
    with pytest.raises(CliError, match=r"nope\.yaml: cannot read"):
        cfg_for("--detector-config", str(tmp_path / "nope.yaml"))
