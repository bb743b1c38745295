"""The DMTrack tracker: detections in, tracks out, one `update()` per frame.

All live tracks are held in arrays (one row per track) and every per-frame step works on all of
them at once: camera-motion warp, Kalman prediction, motion-model prediction, association and the
Kalman update.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dmtrack.association import assign, association_score, innovation_sigma
from dmtrack.boxes import homography_jacobian, iou_matrix, state_to_xyxy, warp_points, xyxy_to_state
from dmtrack.config import TrackerConfig
from dmtrack.kalman import KalmanFilter, KalmanNoise, sigma_of
from dmtrack.motion import history
from dmtrack.motion.base import KalmanMotion, MotionModel
from dmtrack.types import Detections, Track, TrackState

log = logging.getLogger(__name__)


@dataclass
class _Tracks:
    """Row i of every array describes track i.

    mean (N, 8), cov (N, 8, 8)   Kalman posterior (after update) or prior (when unmatched)
    hist (N, T, 8), hist_len (N,) motion history, see dmtrack.motion.history
    sigma (N, 2)                 σ_cx, σ_cy of this frame's prediction (px)
    det_box (N, 4)               xyxy reported for a matched track: the last matched detection (report
                                 "detection"), or its posterior where it agreed with the prior ("consistent")
    ids, state, confirmed, score, cls, start_frame, last_frame   lifecycle bookkeeping
    """

    mean: np.ndarray
    cov: np.ndarray
    hist: np.ndarray
    hist_len: np.ndarray
    sigma: np.ndarray
    det_box: np.ndarray
    ids: np.ndarray
    state: np.ndarray
    confirmed: np.ndarray
    score: np.ndarray
    cls: np.ndarray
    start_frame: np.ndarray
    last_frame: np.ndarray

    @classmethod
    def empty(cls, T: int) -> "_Tracks":
        return cls(
            np.zeros((0, 8)), np.zeros((0, 8, 8)), np.zeros((0, T, 8)), np.zeros(0, np.int64), np.zeros((0, 2)),
            np.zeros((0, 4)), np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros(0, bool), np.zeros(0), np.zeros(0, np.int64),
            np.zeros(0, np.int64), np.zeros(0, np.int64),
        )

    def __len__(self) -> int:
        return len(self.ids)

    def select(self, keep: np.ndarray) -> "_Tracks":
        return _Tracks(**{k: v[keep] for k, v in self.__dict__.items()})

    def append(self, other: "_Tracks") -> "_Tracks":
        return _Tracks(**{k: np.concatenate([v, other.__dict__[k]]) for k, v in self.__dict__.items()})


class Tracker:
    """DMTrack: Kalman filter + motion model + uncertainty-aware association, ByteTrack lifecycle.

    >>> tracker = Tracker(TrackerConfig(frame_rate=25))
    >>> tracks = tracker.update(Detections.from_array(dets))   # dets (M, 6) x1 y1 x2 y2 score cls

    `camera_motion` (3x3) maps the previous frame's pixels to this frame's: every track's state,
    covariance and history are warped by it before prediction, so the motion models only see the
    objects' own motion. `frame_time` (seconds) lets the tracker notice dropped frames: the
    prediction then spans the whole gap.
    """

    def __init__(self, config: TrackerConfig | None = None, motion_model: MotionModel | None = None) -> None:
        self.config = config or TrackerConfig()
        cfg = self.config
        q_scale = (30.0 / cfg.frame_rate) ** cfg.noise_fps_exponent  # per-frame process noise at this frame rate
        self.kf = KalmanFilter(KalmanNoise(cfg.std_weight_position, cfg.std_weight_velocity, cfg.kalman_noise, q_scale))
        self.motion = motion_model or _default_motion(self.config)
        self.T = self.motion.history_length
        self.reset()

    def reset(self) -> None:
        self._tracks = _Tracks.empty(self.T)
        self._next_id = 1  # owned by this tracker: ids are never reused by it
        self.frame_index = 0
        self._last_time: float | None = None
        self._assoc_mean: np.ndarray | None = None
        self._model_rows: np.ndarray | None = None  # rows the motion model predicted this frame
        self.dropped_detections = 0  # non-finite or empty boxes rejected so far

    @property
    def tracks_created(self) -> int:
        """Identities this tracker has handed out so far (ids are 1..tracks_created)."""
        return self._next_id - 1

    @property
    def num_live(self) -> int:
        """Tracks held now (new, tracked and lost)."""
        return len(self._tracks)

    # ------------------------------------------------------------------------------------------
    def update(
        self,
        detections: Detections | np.ndarray,
        frame_time: float | None = None,
        camera_motion: np.ndarray | None = None,
    ) -> list[Track]:
        """Advance one frame; returns the confirmed tracks matched in this frame."""
        cfg = self.config
        dets = self._clean(detections)
        steps = self._frame_steps(frame_time)
        self.frame_index += steps

        # 1. Move every track into this frame's image, then predict where it is now.
        if camera_motion is not None and len(self._tracks):
            self._warp(np.asarray(camera_motion, dtype=np.float64))
        prev_centre = self._tracks.mean[:, :2].copy()
        self._predict(steps)

        t = self._tracks
        n = len(t)
        matched_det = np.full(n, -1, dtype=np.int64)  # detection index per track, -1 = unmatched
        high = np.flatnonzero(dets.scores >= cfg.high_score)
        low = np.flatnonzero((dets.scores >= cfg.low_score) & (dets.scores < cfg.high_score))
        confirmed = np.flatnonzero(t.confirmed)
        unconfirmed = np.flatnonzero(~t.confirmed)

        # 2. Score every track against every detection once; each stage below takes its block.
        self._scores(dets, prev_centre)
        # 3. First stage: high-score detections against confirmed tracks (tracked and lost), and
        #    with unconfirmed_stage="first" the newborn ones too.
        first = np.arange(n) if cfg.unconfirmed_stage == "first" else confirmed
        rest_tracks, rest_high = self._match(first, high, cfg.match_iou, matched_det)
        # 4. Second stage: low-score detections against the confirmed tracks still tracked
        #    (second_stage="all": against every track left).
        if cfg.second_stage == "tracked":
            rest_tracks = rest_tracks[(t.state[rest_tracks] == TrackState.TRACKED) & t.confirmed[rest_tracks]]
        self._match(rest_tracks, low, cfg.match_iou_low, matched_det)
        # 5. Unconfirmed (newborn) tracks against the remaining high-score detections.
        if cfg.unconfirmed_stage == "after":
            _, rest_high = self._match(unconfirmed, rest_high, cfg.match_iou_new, matched_det)
        # 5b. Recovery (lost_recovery="sigma"): confirmed tracks still unmatched against the high-score
        #     detections left, gated in σ units of the predicted centre and by size.
        if cfg.lost_recovery == "sigma":
            rest_high = self._recover(rest_high, matched_det, dets.scores)

        # 6. Kalman update of the matched tracks; the rest keep their prediction.
        self._update_matched(matched_det, dets)
        # 7. Births from the remaining high-score detections.
        self._birth(dets, rest_high[dets.scores[rest_high] >= cfg.new_track_score])
        # 8. Lost and removed tracks, duplicates.
        self._retire()
        return self._report(only_matched=True)

    def lost_tracks(self) -> list[Track]:
        """Confirmed tracks that are coasting: predicted but unmatched in the last frame(s)."""
        return self._report(only_matched=False, state=TrackState.LOST)

    # --- steps ----------------------------------------------------------------------------------
    def _clean(self, detections: Detections | np.ndarray) -> Detections:
        dets = detections if isinstance(detections, Detections) else Detections.from_array(detections)
        b = dets.xyxy
        ok = np.isfinite(b).all(axis=1) & np.isfinite(dets.scores) & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
        if not ok.all():
            bad = int((~ok).sum())
            self.dropped_detections += bad
            log.warning("frame %d: dropped %d detection(s) with non-finite or empty boxes", self.frame_index + 1, bad)
            dets = dets.subset(ok)
        cap = self.config.max_detections
        if len(dets) > cap:
            self.dropped_detections += len(dets) - cap
            log.warning("frame %d: %d detections, only the %d best are used (max_detections)",
                        self.frame_index + 1, len(dets), cap)
            dets = dets.subset(np.sort(np.argsort(-dets.scores, kind="stable")[:cap]))
        return dets

    def _frame_steps(self, frame_time: float | None) -> int:
        """Frames elapsed since the last update: 1, or more when frame_time shows dropped frames."""
        steps = 1
        if frame_time is not None:
            if self._last_time is not None:
                gap = (frame_time - self._last_time) * self.config.frame_rate
                steps = int(min(max(round(gap), 1), self.config.max_time_lost + 1))
            self._last_time = frame_time
        return steps

    def _warp(self, H: np.ndarray) -> None:
        """Map states, covariances and histories through the homography H (previous -> current).

        Centres move by H; velocities and centre covariance by its Jacobian J at the centre;
        heights scale by s = sqrt|det J| (aspect ratios are kept).
        """
        t = self._tracks
        n, T = len(t), self.T
        centres = t.mean[:, :2]
        J = homography_jacobian(H, centres)  # (N, 2, 2)
        s = np.sqrt(np.abs(np.linalg.det(J)))  # (N,)
        M = np.zeros((n, 8, 8))  # state Jacobian of the warp
        M[:, 0:2, 0:2] = J
        M[:, 4:6, 4:6] = J
        M[:, 2, 2] = M[:, 6, 6] = 1.0
        M[:, 3, 3] = M[:, 7, 7] = s
        mean = np.einsum("nij,nj->ni", M, t.mean)
        mean[:, :2] = warp_points(H, centres)
        t.mean = mean
        t.cov = M @ t.cov @ M.transpose(0, 2, 1)

        hist = t.hist.reshape(n * T, 8)  # every stored history entry, warped the same way
        Jh = homography_jacobian(H, hist[:, :2])  # (N*T, 2, 2)
        sh = np.sqrt(np.abs(np.linalg.det(Jh)))
        out = hist.copy()
        out[:, :2] = warp_points(H, hist[:, :2])
        out[:, 4:6] = np.einsum("pij,pj->pi", Jh, hist[:, 4:6])
        out[:, 3] *= sh
        out[:, 7] *= sh
        t.hist = out.reshape(n, T, 8)

    def _predict(self, steps: int) -> None:
        """Kalman prior for every track, and the motion model's prediction in one batched call.

        The learned prediction (and its σ) is what association sees: it chooses which detection
        continues a track. The Kalman filter keeps its own prior for the update, so a poor learned
        prediction never enters the filter's state or velocity (when it did, the drift compounded
        and identity switches doubled: bench/RESULTS_ablations.md). The model is asked for the
        tracks last matched k <= model_max_since frames ago (k = 1 only, unless the model is
        horizon-conditioned): their histories end in k - 1 coasted entries, flagged by the
        missing mask, and one forward pass predicts every k. Older lost tracks keep the Kalman
        prediction (bench/bench_coast.py: where it predicts as well or better).
        """
        t = self._tracks
        self._model_rows = None
        if not len(t):
            return
        mean = t.mean.copy()
        mean[t.state != TrackState.TRACKED, 7] = 0.0  # a lost track's height stops changing (ByteTrack)
        mean[t.state == TrackState.LOST, 4:6] *= self.config.lost_velocity_decay  # and its speed fades
        cov = t.cov
        for _ in range(steps):
            mean, cov = self.kf.predict(mean, cov)
        sigma_kal = sigma_of(cov)
        sigma = sigma_kal
        if not isinstance(self.motion, KalmanMotion) and steps == 1:  # histories hold every frame
            since = self.frame_index - t.last_frame  # (N,) frames since the last match, >= 1
            conditioned = getattr(self.motion, "conditioned", False)
            ask = np.flatnonzero(since <= (self.config.model_max_since if conditioned else 1))
            if len(ask):
                k = since[ask]
                extra = (k, history.missing_mask(k, self.T)) if conditioned else ()  # older models: 4 arguments
                state, sigma_ask = self.motion.predict(t.hist[ask], t.hist_len[ask], mean[ask], sigma_kal[ask], *extra)
                assoc = mean.copy()
                assoc[ask, :4] = state[:, :4]
                sigma = sigma_kal.copy()
                sigma[ask] = sigma_ask
                self._assoc_mean = assoc
                self._model_rows = np.zeros(len(t), bool)
                self._model_rows[ask] = True
        t.mean, t.cov, t.sigma = mean, cov, sigma[:, :2]

    def _scores(self, dets: Detections, prev_centre: np.ndarray) -> None:
        """Association score, IoU and class-compatibility of all (track, detection) pairs (N, M)."""
        t, cfg = self._tracks, self.config
        predicted = self._assoc_mean if self._assoc_mean is not None else t.mean
        self._assoc_mean = None
        sigma = t.sigma
        if cfg.uam_sigma == "innovation" and cfg.assoc != "iou":
            r = np.sqrt(np.diagonal(self.kf.measurement_noise(t.mean), axis1=1, axis2=2)[:, :2])  # σ_R (N, 2)
            sigma = innovation_sigma(sigma, r, predicted[:, :2] - prev_centre, cfg.uam_speed_gain)
        boxes = state_to_xyxy(predicted)
        self._slack = None  # per track and axis: (p + κ|v|) / (w, h) of the predicted box, for _gate
        if cfg.gate_pixel_error > 0 or cfg.gate_speed_gain > 0:
            slack = cfg.gate_pixel_error + cfg.gate_speed_gain * np.abs(t.mean[:, 4:6])  # px
            self._slack = slack / np.maximum(boxes[:, 2:] - boxes[:, :2], 1e-6)
        if cfg.lost_box_buffer > 0:  # coasting k frames: the box widened by b·k (buffered IoU)
            grow = 0.5 * cfg.lost_box_buffer * np.maximum(self.frame_index - t.last_frame - 1, 0)
            half = grow[:, None] * (boxes[:, 2:] - boxes[:, :2])
            boxes = np.concatenate([boxes[:, :2] - half, boxes[:, 2:] + half], axis=1)
        self._score, self._iou = association_score(
            cfg.assoc, boxes, prev_centre, sigma, dets.xyxy,
            (cfg.w_iou, cfg.w_trend, cfg.w_penalty),
        )
        if cfg.gate_pad_px > 0:  # the gates see both boxes grown by p px a side; the score stays plain
            p = cfg.gate_pad_px
            self._iou = iou_matrix(boxes + [-p, -p, p, p], dets.xyxy + [-p, -p, p, p])
        if cfg.fuse_score:  # a confident detection wins a tie (ByteTrack / BoT-SORT "fuse score")
            self._score = self._score * dets.scores[None, :]
        self._same_class = t.cls[:, None] == dets.classes[None, :] if cfg.class_aware else None
        self._predicted, self._det_state = predicted, xyxy_to_state(dets.xyxy)  # for the σ gates
        self._lost_ok = self._lost_gate() if cfg.lost_gate == "sigma" else None

    def _sigma_distance(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centre distance in σ units and height ratio of tracks `rows` vs detections `cols` (R, C) each:

            d² = Σ_{x,y} (c_det - c_pred)² / σ̄²        ratio = h_det / h_pred

        σ̄ is the prediction's σ: the model's for the rows it predicted (its σ head is trained
        against the next detection), sqrt(σ_kal² + σ_R²) for a Kalman prediction (prior spread plus
        the detector's noise R, the innovation of the position)."""
        t = self._tracks
        sig2 = t.sigma[rows] ** 2  # (R, 2)
        kalman = np.ones(len(rows), bool) if self._model_rows is None else ~self._model_rows[rows]
        if kalman.any():
            sig2[kalman] += np.diagonal(self.kf.measurement_noise(t.mean[rows[kalman]]), axis1=1, axis2=2)[:, :2]
        z, pred = self._det_state[cols], self._predicted[rows]  # (C, 4), (R, 8)
        d2 = (((z[None, :, :2] - pred[:, None, :2]) ** 2) / np.maximum(sig2, 1e-12)[:, None, :]).sum(-1)
        ratio = z[None, :, 3] / np.maximum(pred[:, None, 3], 1e-6)
        return d2, ratio

    def _lost_gate(self) -> np.ndarray:
        """lost_gate="sigma" (TrackerConfig): lost-track pairs allowed by the σ gate (N, M), d² <=
        lost_gate_chi2 and the height within a factor 2 (`_sigma_distance`); their score becomes
        max(score, w exp(-d²/2)), w = lost_gate_weight."""
        t = self._tracks
        ok = np.zeros(self._iou.shape, bool)
        lost = np.flatnonzero(t.state == TrackState.LOST)
        if not len(lost) or not self._iou.shape[1]:
            return ok
        d2, ratio = self._sigma_distance(lost, np.arange(self._iou.shape[1]))
        ok[lost] = (d2 <= self.config.lost_gate_chi2) & (ratio >= 0.5) & (ratio <= 2.0)
        like = self.config.lost_gate_weight * np.exp(-0.5 * d2)
        self._score[lost] = np.where(ok[lost], np.maximum(self._score[lost], like), self._score[lost])
        return ok

    def _recover(self, det_idx: np.ndarray, matched_det: np.ndarray, scores: np.ndarray) -> np.ndarray:
        """lost_recovery="sigma": a stage after the main matching. Candidates are the confirmed
        tracks left unmatched (recovery_tracks="lost": only those already lost, of any age;
        "confirmed": also the tracked ones that missed this frame) and the detections in `det_idx`
        (the high-score ones no track took), plus with recovery_newborn the detections a newborn
        (unconfirmed, born last frame) took in the main stages — a lost identity outranks a
        one-frame-old track, which then dies unmatched — and with recovery_low the low-score
        detections (>= low_score) no track took. A pair is allowed when d² <= recovery_chi2 and
        1/r <= h_det/h_pred <= r, r = recovery_size_ratio (`_sigma_distance`), and the classes
        agree (class_aware), and with recovery_unique the detection lies in no other candidate's
        gate; the assignment minimises Σ d², the nearest in σ units. It never takes
        a detection a confirmed track matched. Returns the detections of `det_idx` left for births.
        """
        cfg, t = self.config, self._tracks
        cand = (matched_det < 0) & t.confirmed
        if cfg.recovery_tracks == "lost":
            cand &= t.state == TrackState.LOST
        rows = np.flatnonzero(cand)
        pool = [det_idx]
        if cfg.recovery_newborn:
            pool.append(matched_det[(matched_det >= 0) & ~t.confirmed])
        if cfg.recovery_low:
            free = np.ones(len(scores), bool)
            free[matched_det[matched_det >= 0]] = False
            pool.append(np.flatnonzero(free & (scores >= cfg.low_score) & (scores < cfg.high_score)))
        pool = np.concatenate(pool).astype(np.int64)
        if not len(rows) or not len(pool):
            return det_idx
        block = np.ix_(rows, pool)
        d2, ratio = self._sigma_distance(rows, pool)
        r = cfg.recovery_size_ratio
        allowed = (d2 <= cfg.recovery_chi2) & (ratio >= 1.0 / r) & (ratio <= r)
        if self._same_class is not None:
            allowed &= self._same_class[block]
        if cfg.recovery_unique:  # a detection inside two candidates' gates is left alone (swap risk)
            allowed &= allowed.sum(axis=0, keepdims=True) == 1
        pairs, _, _ = assign(-d2, allowed)
        taken = pool[pairs[:, 1]]
        matched_det[np.isin(matched_det, taken) & ~t.confirmed] = -1  # the newborn loses it (and dies)
        matched_det[rows[pairs[:, 0]]] = taken
        return det_idx[~np.isin(det_idx, taken)]

    def _match(self, track_idx, det_idx, min_iou, matched_det):
        """Associate the given tracks with the given detections; records matches in matched_det.

        Returns the track and detection indices left unmatched.
        """
        if len(track_idx) == 0 or len(det_idx) == 0:
            return track_idx, det_idx
        block = np.ix_(track_idx, det_idx)
        allowed = self._iou[block] >= self._gate(track_idx, min_iou)[:, None]
        if self._lost_ok is not None:  # lost tracks: the σ gate as well (lost_gate="sigma")
            allowed |= self._lost_ok[block]
        if self._same_class is not None:
            allowed &= self._same_class[block]
        pairs, rest_t, rest_d = assign(self._score[block], allowed)
        matched_det[track_idx[pairs[:, 0]]] = det_idx[pairs[:, 1]]
        return track_idx[rest_t], det_idx[rest_d]

    def _gate(self, track_idx: np.ndarray, min_iou: float) -> np.ndarray:
        """The IoU gate of each track (K,): min_iou, lowered for small boxes by gate_pixel_error p.

        min_iou is the IoU of a box with itself shifted by a share r of its size along both axes,
        f = 1 − r = sqrt(2 g / (1 + g)) for g = min_iou. Shifted by r·size + p instead, the overlap
        share per axis is f − p/w (f − p/h), and the gate is the IoU of that shift,
        fx·fy / (2 − fx·fy): unchanged for boxes much larger than p, lower for boxes of a few p,
        never below gate_floor (a pair that barely overlaps is never matched).
        """
        if self._slack is None or min_iou <= 0:
            return np.full(len(track_idx), min_iou)
        f = np.sqrt(2 * min_iou / (1 + min_iou))
        fxy = np.clip(f - self._slack[track_idx], 0.0, None).prod(axis=1)
        return np.maximum(fxy / (2 - fxy), min(min_iou, self.config.gate_floor))

    def _update_matched(self, matched_det: np.ndarray, dets: Detections) -> None:
        t = self._tracks
        hit = np.flatnonzero(matched_det >= 0)
        z_all = t.mean[:, :4].copy()  # history entry: the matched box, else the prediction
        if len(hit):
            z = xyxy_to_state(dets.xyxy[matched_det[hit]])
            t.mean[hit], t.cov[hit], d2 = self.kf.update_with_distance(t.mean[hit], t.cov[hit], z)
            t.det_box[hit] = dets.xyxy[matched_det[hit]]
            if self.config.report == "consistent":  # the detection agreed with the prior: report the smoothed box
                smooth = hit[d2 <= self.config.report_chi2]
                t.det_box[smooth] = state_to_xyxy(t.mean[smooth])
            z_all[hit] = z
            t.score[hit] = dets.scores[matched_det[hit]]
            t.last_frame[hit] = self.frame_index
            t.confirmed[hit] = True  # a newborn matched again is confirmed; lost ones re-activate
            t.state[hit] = TrackState.TRACKED
        if len(t):
            entries = history.new_entry(z_all, t.hist[:, -1])
            t.hist, t.hist_len = history.push(t.hist, t.hist_len, entries)

    def _birth(self, dets: Detections, det_idx: np.ndarray) -> None:
        if len(det_idx) == 0:
            return
        k = len(det_idx)
        z = xyxy_to_state(dets.xyxy[det_idx])
        mean, cov = self.kf.initiate(z)
        first = history.new_entry(z, None)
        ids = np.arange(self._next_id, self._next_id + k)
        self._next_id += k
        born = _Tracks(
            mean=mean, cov=cov, hist=history.init_histories(first, self.T), hist_len=np.ones(k, np.int64),
            sigma=sigma_of(cov)[:, :2], det_box=dets.xyxy[det_idx].copy(), ids=ids, state=np.full(k, TrackState.TRACKED, np.int8),
            # ByteTrack confirms tracks born in the very first frame immediately.
            confirmed=np.full(k, self.frame_index == 1 and self.config.confirm_first_frame), score=dets.scores[det_idx].copy(),
            cls=dets.classes[det_idx].copy(), start_frame=np.full(k, self.frame_index, np.int64),
            last_frame=np.full(k, self.frame_index, np.int64),
        )
        born.state[~born.confirmed] = TrackState.NEW
        self._tracks = self._tracks.append(born)

    def _retire(self) -> None:
        """Unmatched tracked -> lost; unmatched newborn and long-lost -> removed; drop duplicates."""
        t = self._tracks
        missed = t.last_frame < self.frame_index
        t.state[missed & t.confirmed] = TrackState.LOST
        keep = ~(missed & ~t.confirmed)  # a newborn track that was not matched again dies
        keep &= self.frame_index - t.last_frame <= self.config.max_time_lost
        keep &= ~self._duplicates()
        if not keep.all():
            self._tracks = t.select(keep)

    def _duplicates(self) -> np.ndarray:
        """Tracked vs lost pairs overlapping > duplicate_iou: mark the younger of each pair."""
        t = self._tracks
        dup = np.zeros(len(t), bool)
        if self.config.duplicate_iou >= 1.0:  # off: no IoU exceeds 1, skip the (tracked × lost) matrix
            return dup
        tracked = np.flatnonzero((t.state == TrackState.TRACKED) & t.confirmed)
        lost = np.flatnonzero(t.state == TrackState.LOST)
        if len(tracked) == 0 or len(lost) == 0:
            return dup
        boxes = state_to_xyxy(t.mean)
        pi, pj = np.nonzero(iou_matrix(boxes[tracked], boxes[lost]) > self.config.duplicate_iou)
        a, b = tracked[pi], lost[pj]
        age_a = self.frame_index - t.start_frame[a]
        age_b = self.frame_index - t.start_frame[b]
        dup[np.where(age_a > age_b, b, a)] = True
        return dup

    def _report(self, only_matched: bool, state: TrackState = TrackState.TRACKED) -> list[Track]:
        t = self._tracks
        if only_matched:
            rows = np.flatnonzero(t.confirmed & (t.last_frame == self.frame_index))
        else:
            rows = np.flatnonzero(t.state == state)
        boxes = t.det_box[rows] if only_matched and self.config.report != "posterior" else state_to_xyxy(t.mean[rows])
        vel, sigma = t.mean[rows, 4:6], t.sigma[rows]
        ids, scores, classes = t.ids[rows].tolist(), t.score[rows].tolist(), t.cls[rows].tolist()
        states = t.state[rows].tolist()
        ages = (self.frame_index - t.start_frame[rows]).tolist()
        since = (self.frame_index - t.last_frame[rows]).tolist()
        return [
            Track(ids[k], boxes[k], scores[k], classes[k], _STATES[states[k]], vel[k], sigma[k], ages[k], since[k])
            for k in range(len(rows))
        ]


_STATES = {s.value: s for s in TrackState}


def _default_motion(config: TrackerConfig) -> MotionModel:
    if config.motion == "kalman":
        return KalmanMotion(config.history_length)
    from dmtrack.motion.registry import make_motion_model  # torch only when a learned model is asked for

    return make_motion_model(config.motion, config.fusion, config.weights, config.history_length)
