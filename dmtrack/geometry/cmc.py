"""Camera-motion compensation sources: per frame, the homography the tracker removes.

Each source answers ``motion_for_frame(frame_index, unix_time, gray_frame=None) -> (H, name)``:
``H`` (3, 3) maps the previous frame's pixels to this frame's (the tracker's ``camera_motion``),
or ``None`` for no compensation; ``name`` says which source produced it ('telemetry', 'image',
'fused' or 'none') and is counted in ``counts`` for the run summary.

=============  ========================================================================================
name           what
=============  ========================================================================================
``telemetry``  poses from a *pose provider* ``provider(t) -> CameraPose | None`` (e.g. a
               ``mav.telemetry.TelemetryStore``, which is callable) at the exposure time
               ``t = unix_time − latency_s``; ``telemetry_homography(pose_prev, pose_cur, camera)``
``image``      :class:`dmtrack.geometry.image_cmc.ImageMotionEstimator` on the gray frames
``none``       always None
``auto``       telemetry and image fused (:class:`AutoMotionSource`): with both, the telemetry
               homography steers and gates the image fit ('fused'), and is the fallback where the
               image fit is poor ('telemetry'); the image alone where telemetry is stale; every
               frame's source and quality is logged and summarised
=============  ========================================================================================

No MAVLink here: the telemetry source only sees a callable. ``make_cmc_source(name, ...)`` builds one
by name and lists the valid names when the name is unknown.
"""
from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass
from typing import Callable

import numpy as np

from dmtrack.geometry.homography import TelemetryHomography, apply_homography
from dmtrack.geometry.image_cmc import ImageMotionConfig, ImageMotionEstimator, grid_points

log = logging.getLogger(__name__)

__all__ = [
    "CameraMotionSource",
    "TelemetryMotionSource",
    "ImageMotionSource",
    "NoMotionSource",
    "AutoMotionSource",
    "FusionConfig",
    "register_cmc_source",
    "cmc_source_names",
    "make_cmc_source",
]

_REGISTRY: dict[str, type] = {}


def register_cmc_source(name: str):
    """Class decorator: make a CameraMotionSource available to make_cmc_source under ``name``."""

    def deco(cls):
        if name in _REGISTRY:
            raise ValueError(f"CMC source {name!r} is already registered ({_REGISTRY[name].__name__})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def cmc_source_names() -> list[str]:
    return sorted(_REGISTRY)


class CameraMotionSource(ABC):
    """Per-frame camera motion. Subclasses implement :meth:`_motion`.

    Attributes
    ----------
    counts : Counter    frames per producing source ('telemetry' | 'image' | 'none')
    reasons : Counter   why a frame got no compensation
    """

    name = "base"

    def __init__(self) -> None:
        self.counts: Counter = Counter()
        self.reasons: Counter = Counter()

    def motion_for_frame(self, frame_index: int, unix_time: float, gray_frame=None) -> tuple[np.ndarray | None, str]:
        """(H (3, 3) | None, producing source name) for this frame (previous → current pixels)."""
        H, src = self._motion(int(frame_index), float(unix_time), gray_frame)
        self.counts[src] += 1
        return H, src

    @abstractmethod
    def _motion(self, frame_index: int, unix_time: float, gray_frame) -> tuple[np.ndarray | None, str]:
        ...

    def reset(self) -> None:
        """Forget the previous frame (e.g. after a seek)."""

    def summary(self) -> dict:
        return {"source": self.name, "frames": dict(self.counts), "no_compensation_reasons": dict(self.reasons)}


@register_cmc_source("none")
class NoMotionSource(CameraMotionSource):
    """No compensation."""

    def _motion(self, frame_index, unix_time, gray_frame):
        return None, "none"


@register_cmc_source("telemetry")
class TelemetryMotionSource(CameraMotionSource):
    """H from two telemetry poses (dmtrack.geometry.homography.telemetry_homography).

    Parameters
    ----------
    pose_provider : callable(unix_time) -> CameraPose | None
        e.g. a ``mav.telemetry.TelemetryStore``; its ``last_reason`` (when present) is counted.
    camera : CameraModel
    latency_s : float | None
        exposure = frame time − latency_s; None takes camera.latency_s, and when that is unknown
        too, 0 with a warning (DESIGN.md §2: never silently zero).
    use_translation, min_height_m : see telemetry_homography
    """

    def __init__(
        self,
        pose_provider: Callable,
        camera,
        latency_s: float | None = None,
        use_translation: bool = True,
        min_height_m: float = 1.0,
    ) -> None:
        super().__init__()
        if pose_provider is None or not callable(pose_provider):
            raise ValueError("telemetry CMC needs a pose provider: a callable unix_time -> CameraPose | None")
        if camera is None:
            raise ValueError("telemetry CMC needs a CameraModel (camera.yaml)")
        self.pose_provider = pose_provider
        self.camera = camera
        if latency_s is None:
            latency_s = getattr(camera, "latency_s", None)
        if latency_s is None:
            log.warning("telemetry CMC: camera latency unknown (no latency_s in camera.yaml); assumed 0 s")
            latency_s = 0.0
        self.latency_s = float(latency_s)
        self.use_translation = use_translation
        self.min_height_m = min_height_m
        self._homography = TelemetryHomography(camera, use_translation=use_translation, min_height_m=min_height_m)
        self._prev = None
        self.last_reason = "first frame"

    def reset(self) -> None:
        self._prev = None

    def pose(self, unix_time: float):
        """The provider's pose at this frame's exposure time (None with ``last_reason``)."""
        pose = self.pose_provider(unix_time - self.latency_s)
        if pose is None:
            owner = getattr(self.pose_provider, "__self__", self.pose_provider)   # store or store.pose_at
            self.last_reason = str(getattr(owner, "last_reason", "no pose"))
        return pose

    def homography(self, unix_time: float) -> np.ndarray | None:
        """H from the previous call's pose to this one's; updates the previous pose."""
        pose = self.pose(unix_time)
        prev, self._prev = self._prev, pose
        if pose is None:
            return None
        if prev is None:
            self.last_reason = "no pose for the previous frame"
            return None
        return self._homography(prev, pose)

    def _motion(self, frame_index, unix_time, gray_frame):
        H = self.homography(unix_time)
        if H is None:
            self.reasons[self.last_reason] += 1
            return None, "none"
        return H, "telemetry"


@register_cmc_source("image")
class ImageMotionSource(CameraMotionSource):
    """H from consecutive gray frames (ImageMotionEstimator)."""

    def __init__(
        self, config: ImageMotionConfig | None = None, estimator: ImageMotionEstimator | None = None, camera=None
    ) -> None:
        """camera: optional CameraModel; with lens distortion H is in undistorted pixels like telemetry's."""
        super().__init__()
        self.estimator = estimator if estimator is not None else ImageMotionEstimator(config or ImageMotionConfig(), camera)
        self._warned = False

    def reset(self) -> None:
        self.estimator.reset()

    def push(self, gray_frame) -> None:
        self.estimator.push(gray_frame)

    def _motion(self, frame_index, unix_time, gray_frame):
        if gray_frame is None:
            if not self._warned:
                self._warned = True
                log.warning("image CMC: no frame given (frame %d); no compensation", frame_index)
            self.reasons["no frame"] += 1
            return None, "none"
        H = self.estimator.update(gray_frame)
        if H is None:
            self.reasons[f"image: {self.estimator.last.reason}"] += 1
            return None, "none"
        return H, "image"


@dataclass(frozen=True)
class FusionConfig:
    """When the ``auto`` source trusts the image fit over its telemetry prior (AutoMotionSource).

    max_rms_px          float  an image fit whose inlier RMS residual (full-resolution px) exceeds this
                               is poor (blur, parallax, a mover taken for the ground) → telemetry
    max_disagreement_px float  an image fit farther than this from the telemetry prior (RMS over a
                               3×3 grid of the frame, image_cmc.grid_distance) is not trusted →
                               telemetry; the prior gate (ImageMotionConfig.prior_gate_px) already
                               bounds the matches, this bounds the fitted H where there are none
    telemetry_sigma_px  float  σ of the telemetry homography's error at the grid points (px, per frame
                               pair, latency known); with a good image fit the two are blended point by
                               point with weights 1/σ² (σ_image² = rms² · 8 / inliers, the fit's
                               prediction variance for 8 dof); inf: the image fit alone
    support_ratio       float  when the guided fit is poor, the same frame pair is fitted again without
                               the prior (ImageMotionEstimator.refit_unguided); that fit is used
                               (source 'image') when it is good (accepted, RMS ≤ max_rms_px) and its
                               RANSAC inliers are ≥ support_ratio × the matches the telemetry homography
                               explains to within ransac_px (prior_support) — the images then show a
                               camera motion telemetry does not (a soft mount's wobble, a latency error
                               during a fast rotation). Lower: trusts the image against telemetry sooner,
                               and a mover covering more than 1/(1 + support_ratio) of the tracked
                               corners can be taken for the ground; higher: keeps a wrong telemetry
                               homography longer. inf: never overrule telemetry (the older rule)
    overrule_min_ratio  float  and that refit's inliers must be at least this share of the tracked
                               corners (0.25 = ImageMotionConfig.min_inlier_ratio: no extra condition).
                               Higher asks the images to be nearly unanimous before they overrule
                               telemetry: the refits of a wobbling mount have ratios ≥ 0.95 in 90 % of
                               frames, those on moving-only textureless ground (RANSAC picks a group of
                               movers) 0.59 median; but 0.9 lost 4.9 HOTA on the tune hard suite
                               (53.2 → 48.3, bench/RESULTS_cmc.md): the frames it refuses go to a
                               telemetry homography timed with a latency not yet known, and one such
                               frame in a fast rotation costs more than a mover-biased fit
    guide_unknown_latency bool True: the telemetry prior steers and gates the image fit even while the
                               capture latency is not yet known (the app's first seconds; offline, a
                               whole textureless video the image latency estimate never settles on),
                               timed with the latency in use (0 s until adopted); where that timing
                               error exceeds the gate, the unguided refit (support_ratio) takes over.
                               False: unguided image fit until the latency is known (the older rule;
                               on moving-only, textureless ground it locks on movers)
    telemetry_before_latency bool False: while the latency is not yet known, a frame whose image fits
                               are all poor gets no compensation ('none'); True: the telemetry homography
                               timed with the latency in use (0 s until adopted; the older rule). A
                               homography late by the capture delay is wrong by about as much as no
                               compensation (bench_cmc_truth.py --latency 0), and mixing it in is worse:
                               tune jerky_sea (too few corners, latency never adopted from its images)
                               58.6 / 72.1 HOTA / IDF1 with False, 54.7 / 64.4 with True; no other
                               tune recording changed (bench/RESULTS_cmc.md)
    """

    max_rms_px: float = 2.5
    max_disagreement_px: float = 30.0
    telemetry_sigma_px: float = float("inf")
    support_ratio: float = 2.0
    overrule_min_ratio: float = 0.25
    guide_unknown_latency: bool = True
    telemetry_before_latency: bool = False

    def __post_init__(self) -> None:
        for name in ("max_rms_px", "max_disagreement_px", "telemetry_sigma_px", "support_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FusionConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.overrule_min_ratio <= 1:
            raise ValueError(f"FusionConfig.overrule_min_ratio must be in (0, 1], got {self.overrule_min_ratio!r}")


@register_cmc_source("auto")
class AutoMotionSource(CameraMotionSource):
    """Telemetry and image together: the telemetry homography is the prior of the image fit.

    Per frame, with ``H_t`` the telemetry homography (None when a pose is missing or stale) and
    the gray frame ``g`` (None without video):

    ===============================================  =========================================  ===========
    case                                             H                                          source
    ===============================================  =========================================  ===========
    ``H_t``, ``g``, latency known, image fit good    image fit steered and gated by ``H_t``     'fused'
    ``H_t``, ``g``, latency known, image fit poor,   the unguided refit of the same pair        'image'
    unguided refit good, ≥ support_ratio × the
    matches ``H_t`` explains and inlier ratio ≥
    overrule_min_ratio (FusionConfig)
    ``H_t``, ``g``, latency known, both fits poor    ``H_t``                                    'telemetry'
    ``H_t``, ``g``, latency unknown, both fits poor  None (telemetry_before_latency: ``H_t``)    'none'
    ``H_t``, ``g``, latency not yet known            as known, ``H_t`` timed with the latency   as above
                                                     in use (guide_unknown_latency; False: the
                                                     unguided fit if good, else ``H_t``)
    ``H_t``, no ``g``                                ``H_t``                                    'telemetry'
    no ``H_t`` (telemetry stale), ``g``              unguided image fit if it is accepted       'image' | 'none'
    neither                                          None                                       'none'
    ===============================================  =========================================  ===========

    *Good* is: the estimator accepted the fit (≥ min_inliers RANSAC inliers of the gated matches, or
    a similarity from ≥ min_fit_points, and an inlier ratio ≥ min_inlier_ratio), its inlier RMS is
    ≤ ``fusion.max_rms_px`` and it is within ``fusion.max_disagreement_px`` of ``H_t``. The image
    wins when it is good because it measures the motion of this frame pair directly, while the
    telemetry homography carries the attitude's slow bias and the capture-delay error; telemetry
    wins when the image has too little texture, blur or a mover filling the view. *Latency not yet
    known* (``latency_known`` False, set by the app while its online estimate settles): a prior
    timed with a wrong capture delay steers and gates the fit wrongly where that error exceeds the
    gate; the unguided refit then takes over, so the prior is used from the first frame
    (``guide_unknown_latency``). Without it an unguided fit on ground with no texture of its own
    follows the movers (measured: bench/RESULTS_cmc.md, jerky_featureless).

    Every frame's source and quality (inliers, RMS, agreement with the prior) is logged at DEBUG
    and summarised in :meth:`summary`.
    """

    def __init__(self, telemetry: TelemetryMotionSource | None, image: ImageMotionSource | None,
                 fusion: FusionConfig | None = None) -> None:
        super().__init__()
        self.telemetry = telemetry
        self.image = image
        self.fusion = fusion or FusionConfig()
        self.latency_known = True
        self._using: str | None = None
        self.quality: dict[str, dict[str, list]] = {}     # source -> {'inliers'|'rms_px'|'agreement_px': [...]}
        self.fallbacks: Counter = Counter()                # why a frame with both fell back to telemetry
        self.overruled: Counter = Counter()                # guided fit poor (why), unguided refit used

    def reset(self) -> None:
        for s in (self.telemetry, self.image):
            if s is not None:
                s.reset()

    def _switch(self, to: str, frame_index: int, why: str) -> None:
        if to == self._using:
            return
        if self._using is None:
            log.info("camera motion: using %s from frame %d", to, frame_index)
        elif to in ("telemetry", "fused") and self._using in ("image", "none") and why != "image fit poor":
            log.info("camera motion: telemetry back at frame %d (%s)", frame_index, to)
        elif why in ("telemetry overruled by the image", "image fit poor, latency not yet known"):
            log.info("camera motion: %s from frame %d (%s)", to, frame_index, why)
        elif to in ("image", "none") and why:
            log.warning("camera motion: telemetry unavailable at frame %d (%s); falling back to %s", frame_index, why, to)
        else:
            log.info("camera motion: %s from frame %d (%s)", to, frame_index, why)
        self._using = to

    def _poor(self, H, prior) -> tuple[str, str]:
        """('', '') when the last image fit is good (class docstring), else (kind, why not); kind
        is 'no fit' | 'residual' | 'disagreement'."""
        last = self.image.estimator.last
        if H is None:
            return "no fit", f"image: {last.reason}"
        if last.rms_px > self.fusion.max_rms_px:
            return "residual", f"image residual {last.rms_px:.1f} px > {self.fusion.max_rms_px:g}"
        if prior is not None and last.agreement_px > self.fusion.max_disagreement_px:
            return "disagreement", f"image {last.agreement_px:.0f} px from telemetry > {self.fusion.max_disagreement_px:g}"
        return "", ""

    def _blend(self, H_i: np.ndarray, H_t: np.ndarray, shape: tuple) -> np.ndarray:
        """The homography through the 1/σ²-weighted means of where H_i and H_t put a 3×3 grid of
        the frame (FusionConfig.telemetry_sigma_px)."""
        import cv2

        last = self.image.estimator.last
        var_i = max(last.rms_px, 0.05) ** 2 * 8.0 / max(last.inliers, 8)
        w = (1.0 / var_i) / (1.0 / var_i + 1.0 / self.fusion.telemetry_sigma_px ** 2)
        g = grid_points(shape)
        x = w * apply_homography(H_i, g) + (1 - w) * apply_homography(H_t, g)
        H, _ = cv2.findHomography(g, x, 0)
        return H_i if H is None else H / H[2, 2]

    def _record(self, frame_index: int, source: str) -> None:
        last = self.image.estimator.last if self.image is not None else None
        q = self.quality.setdefault(source, {"inliers": [], "rms_px": [], "agreement_px": []})
        if last is not None and source in ("fused", "image"):
            q["inliers"].append(last.inliers)
            q["rms_px"].append(last.rms_px)
            q["agreement_px"].append(last.agreement_px)
        if log.isEnabledFor(logging.DEBUG):
            log.debug("camera motion frame %d: %s%s", frame_index, source, "" if last is None or last.H is None else
                      f" ({last.model} {last.inliers}/{last.tracked} inliers, rms {last.rms_px:.2f} px, "
                      f"{last.agreement_px:.1f} px from telemetry)")

    def _motion(self, frame_index, unix_time, gray_frame):
        H, src = self._choose(frame_index, unix_time, gray_frame)
        self._record(frame_index, src)
        return H, src

    def _choose(self, frame_index, unix_time, gray_frame):
        why = "no telemetry source"
        H_t = None
        if self.telemetry is not None:
            H_t = self.telemetry.homography(unix_time)
            if H_t is None:
                why = self.telemetry.last_reason
        image = self.image if (self.image is not None and gray_frame is not None) else None
        if H_t is not None:
            if image is None:
                self._switch("telemetry", frame_index, "no video")
                return H_t, "telemetry"
            prior = H_t if (self.latency_known or self.fusion.guide_unknown_latency) else None
            H = image.estimator.update(gray_frame, prior=prior)
            kind, poor = self._poor(H, prior)
            if not kind:
                src = "fused" if prior is not None else "image"
                self._switch(src, frame_index, "image fit good")
                if prior is not None and np.isfinite(self.fusion.telemetry_sigma_px):
                    H = self._blend(H, H_t, gray_frame.shape)
                return H, src
            if prior is not None and np.isfinite(self.fusion.support_ratio):
                H_u = image.estimator.refit_unguided()
                last = image.estimator.last
                if (H_u is not None and last.rms_px <= self.fusion.max_rms_px
                        and last.inlier_ratio >= self.fusion.overrule_min_ratio
                        and last.inliers >= self.fusion.support_ratio * max(last.prior_support, 0)):
                    self.overruled[kind] += 1
                    self._switch("image", frame_index, "telemetry overruled by the image")
                    return H_u, "image"
            if not self.latency_known and not self.fusion.telemetry_before_latency:
                self.reasons[f"latency not yet known; image: {image.estimator.last.reason}"] += 1
                self._switch("none", frame_index, "image fit poor, latency not yet known")
                return None, "none"
            self.fallbacks[kind] += 1
            self._switch("telemetry", frame_index, "image fit poor")
            return H_t, "telemetry"
        if image is not None:
            H = image.estimator.update(gray_frame)
            self._switch("image", frame_index, why)
            if H is not None:
                return H, "image"
            self.reasons[f"{why}; image: {image.estimator.last.reason}"] += 1
            return None, "none"
        self._switch("none", frame_index, why)
        self.reasons[why] += 1
        return None, "none"

    def summary(self) -> dict:
        """counts, reasons, fallbacks to telemetry, and per source the image fit's quality
        (median inliers, median / p90 RMS residual and agreement with telemetry, px)."""
        out = super().summary()
        out["latency_known"] = self.latency_known
        out["fallbacks_to_telemetry"] = dict(self.fallbacks)
        out["telemetry_overruled"] = dict(self.overruled)
        qual = {}
        for src, q in self.quality.items():
            if not q["inliers"]:
                continue
            rms, agree = np.asarray(q["rms_px"], float), np.asarray(q["agreement_px"], float)
            agree = agree[np.isfinite(agree)]
            qual[src] = {
                "inliers_p50": float(np.median(q["inliers"])),
                "rms_px_p50": float(np.nanmedian(rms)), "rms_px_p90": float(np.nanpercentile(rms, 90)),
                "agreement_px_p50": float(np.median(agree)) if len(agree) else None,
                "agreement_px_p90": float(np.percentile(agree, 90)) if len(agree) else None,
            }
        out["quality"] = qual
        return out


def make_cmc_source(
    name: str,
    *,
    pose_provider: Callable | None = None,
    camera=None,
    latency_s: float | None = None,
    image_config: ImageMotionConfig | None = None,
    use_translation: bool = True,
    min_height_m: float = 1.0,
    fusion: FusionConfig | None = None,
) -> CameraMotionSource:
    """Build a CMC source by name ('auto', 'image', 'none', 'telemetry' or a registered one).

    telemetry needs ``pose_provider`` and ``camera``; auto uses them when given (else image only);
    image/auto take ``image_config`` (and ``camera``: with lens distortion the image estimate is made
    in undistorted pixels too). Raises ValueError listing the valid names for an unknown one.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown camera-motion source {name!r}; valid: {', '.join(cmc_source_names())}")

    def tel():
        return TelemetryMotionSource(pose_provider, camera, latency_s, use_translation, min_height_m)

    if name == "telemetry":
        return tel()
    if name == "image":
        return ImageMotionSource(image_config, camera=camera)
    if name == "none":
        return NoMotionSource()
    if name == "auto":
        t = tel() if (pose_provider is not None and camera is not None) else None
        if t is None:
            log.info("camera motion auto: no telemetry/camera given; image only")
        return AutoMotionSource(t, ImageMotionSource(image_config, camera=camera), fusion)
    return _REGISTRY[name]()
