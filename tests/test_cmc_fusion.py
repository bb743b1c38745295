"""dmtrack.geometry.cmc.AutoMotionSource fusion rule and ImageMotionEstimator's prior.

Frames are a textured image warped by known homographies (built here from rotation, scale and
shift, independently of the code under test); the "telemetry" prior is that known H perturbed
by a known error, handed in through a stand-in with the TelemetryMotionSource interface that
AutoMotionSource reads (``homography(t)``, ``last_reason``, ``reset()``).
"""
from __future__ import annotations

import numpy as np
import pytest

from dmtrack.geometry.cmc import AutoMotionSource, FusionConfig, ImageMotionSource
from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator, grid_distance

from test_image_cmc import H_, W, corner_error, known_H, texture, warp


class PriorStandIn:
    """TelemetryMotionSource's interface with a scripted H per call (None: stale)."""

    def __init__(self, script):
        self.script = list(script)
        self.last_reason = ""
        self.latency_s = 0.0

    def homography(self, unix_time):
        H = self.script.pop(0)
        self.last_reason = "" if H is not None else "telemetry stale"
        return H

    def reset(self):
        pass


def shift(tx, ty):
    return np.array([[1, 0, tx], [0, 1, ty], [0, 0, 1.0]])


def test_grid_distance_of_a_shift():
    assert grid_distance(shift(3, 4), np.eye(3), (H_, W)) == pytest.approx(5.0)


def test_prior_steers_lk_past_its_reach():
    """A 260 px jump (65 px at the 0.25 processing scale) is beyond the unguided pyramid's reach;
    with a prior 10 px off, LK starts near the answer and the fit is sub-pixel."""
    f0 = texture(3)
    Ht = known_H(1.0, 260.0, -40.0)
    f1 = warp(f0, Ht)
    blind = ImageMotionEstimator()
    blind.update(f0)
    H_blind = blind.update(f1)
    assert H_blind is None or corner_error(H_blind, Ht) > 5.0
    prior = shift(10.0, 0.0) @ Ht
    est = ImageMotionEstimator()
    est.update(f0)
    H = est.update(f1, prior=prior)
    assert H is not None and est.last.prior and est.last.model == "homography"
    assert corner_error(H, Ht) < 1.0
    # agreement: the fit's distance from the prior is the prior's own error (10 px on the grid)
    assert est.last.agreement_px == pytest.approx(grid_distance(Ht, prior, f1.shape), abs=0.5)


def test_prior_gate_removes_a_mover_covering_most_of_the_view():
    """A mover over 60 % of the frame shifts 40 px against the ground: RANSAC alone takes the mover
    (most points); gated against a prior 3 px off the ground's motion, the ground is found."""
    ground = texture(4)
    Ht = known_H(0.3, 6.0, 2.0)
    f0, f1 = ground.copy(), warp(ground, Ht)
    mover = texture(11, 900, 600)
    f0[60:660, 40:940] = mover[:600, :900]
    f1[60:660, 80:980] = mover[:600, :900]          # 40 px right: not the camera
    blind = ImageMotionEstimator(ImageMotionConfig(max_corners=200, min_inlier_ratio=0.05))
    blind.update(f0)
    H_blind = blind.update(f1)
    assert H_blind is None or corner_error(H_blind, Ht) > 20.0
    est = ImageMotionEstimator(ImageMotionConfig(max_corners=200, min_inlier_ratio=0.05))
    est.update(f0)
    H = est.update(f1, prior=shift(3.0, 0.0) @ Ht)
    assert H is not None and corner_error(H, Ht) < 1.5


def test_few_matches_give_a_similarity():
    """Texture only in a corner: fewer than min_inliers matches; with a prior a similarity is fitted."""
    f0 = np.full((H_, W), 128, np.uint8)
    f0[40:200, 60:260] = texture(5, 200, 160)
    Ht = known_H(0.5, 4.0, 3.0, s=1.0, px=0.0)           # rotation + shift: a similarity
    f1 = warp(f0, Ht)
    cfg = ImageMotionConfig(min_inliers=60, min_fit_points=8)
    est = ImageMotionEstimator(cfg)
    est.update(f0)
    assert est.update(f1) is None                        # unguided: too few for a homography
    est = ImageMotionEstimator(cfg)
    est.update(f0)
    H = est.update(f1, prior=Ht)
    assert H is not None and est.last.model == "similarity" and est.last.inliers < 60
    box = np.array([[60, 40], [260, 40], [260, 200], [60, 200]], float)
    q = np.c_[box, np.ones(4)]
    a, b = q @ H.T, q @ Ht.T
    assert np.abs(a[:, :2] / a[:, 2:] - b[:, :2] / b[:, 2:]).max() < 1.0


def auto(script, config=None, fusion=None):
    return AutoMotionSource(PriorStandIn(script), ImageMotionSource(config), fusion)


def test_fused_uses_the_image_fit_not_the_prior():
    f0 = texture(6)
    Ht = known_H(0.8, 15.0, -5.0)
    prior = shift(6.0, -4.0) @ Ht                        # telemetry 7 px off
    src = auto([None, prior])
    assert src.motion_for_frame(1, 0.0, f0) == (None, "none")   # first frame: nothing to compare
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "fused" and corner_error(H, Ht) < 1.0
    s = src.summary()
    assert s["frames"] == {"none": 1, "fused": 1}
    assert s["quality"]["fused"]["agreement_px_p50"] == pytest.approx(grid_distance(Ht, prior, (H_, W)), abs=0.5)


def test_poor_image_falls_back_to_telemetry():
    """Textureless frames (water, fog): the image cannot fit, telemetry's H is used as is; a fit
    too far from telemetry is not trusted either."""
    flat = np.full((H_, W), 100, np.uint8)
    prior = known_H(0.4, 8.0, 1.0)
    src = auto([prior, prior])
    src.motion_for_frame(1, 0.0, flat)
    H, name = src.motion_for_frame(2, 0.1, flat)
    assert name == "telemetry" and np.array_equal(H, prior)
    assert src.fallbacks["no fit"] == 2
    # disagreement: the image moved 20 px, telemetry says 0; limit 10 px → telemetry (with the
    # unguided refit switched off: support_ratio inf, the rule before it)
    f0 = texture(7)
    src = auto([None, np.eye(3)], fusion=FusionConfig(max_disagreement_px=10.0, support_ratio=float("inf")))
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, shift(20.0, 0.0)))
    assert name == "telemetry" and np.array_equal(H, np.eye(3)) and src.fallbacks["disagreement"] == 1


def test_unknown_latency_and_poor_image_can_give_no_compensation():
    """Flat frames while the latency is unknown: no compensation by default, telemetry (timed with
    0 s) with telemetry_before_latency True; once the latency is known, telemetry either way."""
    flat = np.full((H_, W), 100, np.uint8)
    prior = known_H(0.4, 8.0, 1.0)
    for before, expect in ((True, "telemetry"), (False, "none")):
        src = auto([prior, prior, prior], fusion=FusionConfig(telemetry_before_latency=before))
        src.latency_known = False
        src.motion_for_frame(1, 0.0, flat)
        H, name = src.motion_for_frame(2, 0.1, flat)
        assert name == expect and (H is None) == (expect == "none")
        src.latency_known = True
        assert src.motion_for_frame(3, 0.2, flat)[1] == "telemetry"


def test_stale_telemetry_falls_back_to_the_image():
    f0 = texture(8)
    Ht = known_H(0.6, -9.0, 4.0)
    src = auto([None, None])
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "image" and corner_error(H, Ht) < 1.0
    assert not src.image.estimator.last.prior


def test_latency_unknown_image_runs_unguided():
    """While the capture delay is unknown: with guide_unknown_latency False the prior (timed
    wrongly) neither steers nor gates; by default it does, the guided fit fails on the 200 px error
    and the unguided refit (support 0 for the prior) gives the image's H."""
    f0 = texture(9)
    Ht = known_H(0.6, 12.0, 4.0)
    wrong = shift(200.0, 0.0) @ Ht                       # far off: would gate every match out
    src = auto([None, wrong], fusion=FusionConfig(guide_unknown_latency=False))
    src.latency_known = False
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "image" and corner_error(H, Ht) < 1.0 and not src.overruled
    src = auto([None, wrong])
    src.latency_known = False
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "image" and corner_error(H, Ht) < 1.0 and src.overruled["no fit"] == 1
    # known: the wrong prior gates all out → telemetry (refit off) ...
    src = auto([None, wrong], fusion=FusionConfig(support_ratio=float("inf")))
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "telemetry" and np.array_equal(H, wrong)
    # ... or, by default, the unguided refit, which the wrong prior explains nowhere (support 0)
    src = auto([None, wrong])
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    assert name == "image" and corner_error(H, Ht) < 1.0 and src.overruled["no fit"] == 1


def test_image_overrules_telemetry_only_with_more_support():
    """Telemetry misses a 30 px camera shift (a soft mount's wobble): the guided fit gates every
    match out, the unguided refit explains them (≈ all inliers) and telemetry explains none →
    'image', its H within 1 px. Where the prior is right the guided fit is good and no refit runs
    (flat images: test_poor_image_falls_back_to_telemetry, the refit fails too)."""
    f0 = texture(11)
    Ht = known_H(0.5, 4.0, -3.0)
    missed = shift(30.0, -10.0) @ Ht                    # what the camera really did
    src = auto([None, Ht])
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, missed))
    last = src.image.estimator.last
    assert name == "image" and corner_error(H, missed) < 1.0
    assert last.prior_support == 0 and last.inliers >= 20 and not last.prior
    assert last.agreement_px == pytest.approx(grid_distance(missed, Ht, (H_, W)), abs=1.0)
    assert src.summary()["telemetry_overruled"] == {"no fit": 1}
    # support: the prior explains 0 matches, so any finite ratio lets the refit in; a prior that is
    # right everywhere (support = tracked) with a mover-free image needs no refit at all (guided OK)
    src = auto([None, missed])
    src.motion_for_frame(1, 0.0, f0)
    assert src.motion_for_frame(2, 0.1, warp(f0, missed))[1] == "fused"


def test_fusion_config_validation():
    with pytest.raises(ValueError, match="max_rms_px"):
        FusionConfig(max_rms_px=0)
    with pytest.raises(ValueError, match="prior_gate_px"):
        ImageMotionConfig(prior_gate_px=0)
    with pytest.raises(ValueError, match="support_ratio"):
        FusionConfig(support_ratio=0)
    with pytest.raises(ValueError, match="overrule_min_ratio"):
        FusionConfig(overrule_min_ratio=1.5)


def test_blend_is_the_weighted_mean_of_image_and_telemetry():
    """telemetry_sigma_px finite: the fused H puts the frame's grid at the 1/σ²-weighted mean of
    where the image fit and telemetry put it (σ_image² = rms² · 8 / inliers)."""
    f0 = texture(12)
    Ht = known_H(0.5, 10.0, 3.0)
    prior = shift(4.0, 0.0) @ Ht
    src = auto([None, prior], fusion=FusionConfig(telemetry_sigma_px=0.3))
    src.motion_for_frame(1, 0.0, f0)
    H, name = src.motion_for_frame(2, 0.1, warp(f0, Ht))
    last = src.image.estimator.last
    assert name == "fused"
    var_i = max(last.rms_px, 0.05) ** 2 * 8 / last.inliers
    w = (1 / var_i) / (1 / var_i + 1 / 0.3 ** 2)
    assert 0.05 < w < 0.95                              # a real blend, not one of the two
    pts = np.array([[128.0, 72.0], [640.0, 360.0], [1152.0, 648.0]])
    q = np.c_[pts, np.ones(3)]
    def at(M):
        r = q @ M.T
        return r[:, :2] / r[:, 2:]
    expect = w * at(last.H) + (1 - w) * at(prior)
    assert np.abs(at(H) - expect).max() < 0.05
