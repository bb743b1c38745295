"""The nested --config sections (telemetry:, follow:, safety:, link:): one scheme, validated with the file
and the dotted field named; the flat `follow: MODE` key keeps working."""
from __future__ import annotations

import pytest

from companion.app_cli import build_parser, config_from_args
from companion.cli.errors import CliError
from companion.follow import FollowSettings


def cfg(tmp_path, text: str, *argv):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return config_from_args(build_parser().parse_args(["--config", str(p), *argv]))


def test_flat_follow_mode_still_works(tmp_path):
    c = cfg(tmp_path, "follow: gimbal\n")
    assert c.follow == "gimbal" and c.follow_settings is None


def test_nested_follow_and_safety_sections(tmp_path):
    c = cfg(tmp_path, "follow:\n  mode: vehicle\n  stream_hz: 5\n  gimbal: {max_rate_deg_s: 20, kp: 2}\n"
                      "  vehicle: {standoff: 15}\nsafety:\n  allowed_modes: [GUIDED]\n  telemetry_timeout_s: 0.8\n"
                      "  autopilot: px4\n")
    assert c.follow == "vehicle"
    assert isinstance(c.follow_settings, FollowSettings) and c.follow_settings.stream_hz == 5.0
    assert c.follow_settings.gimbal.max_rate_deg_s == 20.0 and c.follow_settings.gimbal.kp == 2.0
    assert c.follow_settings.vehicle.standoff == 15.0
    assert c.safety.allowed_modes == ("GUIDED",) and c.safety.telemetry_timeout_s == 0.8 and c.safety.autopilot == "px4"
    assert cfg(tmp_path, "safety: {allowed_modes: null}\n").safety.allowed_modes is None
    assert cfg(tmp_path, "follow: {mode: vehicle}\n", "--follow", "gimbal").follow == "gimbal"    # the flag wins


def test_link_section(tmp_path):
    c = cfg(tmp_path, "link: {link_timeout_s: 1.5, reconnect_interval_s: 0.5}\n")
    assert c.link.link_timeout_s == 1.5 and c.link.reconnect_interval_s == 0.5 and c.link.default_baud == 57600
    assert cfg(tmp_path, "status_hz: 5\n").link is None        # no section: MavLink's defaults


@pytest.mark.parametrize("text, message", [
    ("follow: {mode: gimbal, gimbal: {kp: fast}}\n", "c.yaml: follow.gimbal.kp: expected a number, got 'fast'"),
    ("follow: {gimbal: {max_rate: 30}}\n", "c.yaml: follow.gimbal.max_rate: unknown key"),
    ("follow: {gimbal: {max_rate_deg_s: -1}}\n", "c.yaml: follow.gimbal: GimbalFollowConfig.max_rate_deg_s must be"),
    ("follow: {stream_hz: 1}\n", "c.yaml: follow: FollowSettings.stream_hz must be 2..50 Hz"),
    ("safety: {require_armed: maybe}\n", "c.yaml: safety.require_armed: expected bool"),
    ("safety: {autopilot: inav}\n", "c.yaml: safety: SafetyConfig.autopilot must be one of auto"),
    ("safety: [1, 2]\n", "c.yaml: safety: expected a mapping"),
    ("telemetry: {capacity: big}\n", "c.yaml: telemetry.capacity: expected a number"),
    ("link: {link_timeout_s: -1}\n", "c.yaml: link: LinkConfig.link_timeout_s must be >= 0"),
    ("link: {timeout: 1}\n", "c.yaml: link.timeout: unknown key"),
    ("link: 3\n", "c.yaml: link: expected a mapping"),
])
def test_bad_sections_name_the_file_and_field(tmp_path, text, message):
    with pytest.raises(CliError) as e:
        cfg(tmp_path, text)
    assert message in str(e.value), str(e.value)
