"""Step 6 of a frame: follow the selected target (gimbal or vehicle), through the safety gate.

One object owns the follow state of a run — the safety gate, the session that sends and stops
follow commands (:class:`mav.follow.FollowSession`), the gimbal rate controller and the
"suspended" flag (a ground station took the gimbal: no following until the operator selects
again) — so that every way following ends goes through :meth:`FollowStep.stop`.

Per frame (:meth:`FollowStep.step`): the gate decides from the target's state (its coast / lost
timers, :mod:`companion.target`), the link, the vehicle's heartbeat and the attitude's age; the
session sends what the profile's mode takes:

* gimbal: pitch / yaw rates that put the optical axis on the target's box centre
  (:class:`companion.follow.GimbalController`), held (no motor command) when the newer of vehicle
  and gimbal attitude is older than ``gimbal.max_pose_age_s``;
* vehicle, FOLLOW mode: the FOLLOW_TARGET beacon (the target's lat/lon/alt and velocity);
* vehicle, GUIDED: a velocity setpoint from :func:`companion.follow.follow_velocity` with the
  target's ground fix and its velocity filter (reset on every selection, bounded).

Following is off without geometry (no camera.yaml: the mount is unknown).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace
from typing import Callable

import numpy as np

from companion.follow import FollowSettings, GimbalController, follow_velocity
from dmtrack.geometry.geodetic import ned_to_geodetic

__all__ = ["FollowStep"]


class FollowStep:
    """The follow state of one run (module docstring).

    mode          'off' | 'gimbal' | 'vehicle' (AppConfig.follow)
    settings      FollowSettings (AppConfig.follow_settings or the defaults)
    send          send(msg, as_ids) — FollowSession's way out (the link and companion.tlog)
    statustext    statustext(severity, text)
    """

    def __init__(self, config, camera, send: Callable, statustext: Callable, *, geometry: bool) -> None:
        from mav.follow import FollowConfig, FollowEncoder, FollowSession, SafetyConfig, SafetyGate

        self.mode = config.follow
        self.camera = camera
        self.geometry = geometry
        fs = config.follow_settings or FollowSettings()
        self.settings = fs
        self.encoder = FollowEncoder(FollowConfig(
            sysid=config.sysid, compid=config.compid, autopilot_sysid=config.autopilot[0],
            autopilot_compid=config.autopilot[1], beacon_sysid=config.beacon_sysid,
            max_gimbal_rate_rad_s=math.radians(fs.gimbal.max_rate_deg_s), max_speed_xy_m_s=fs.vehicle.max_speed,
            max_speed_z_m_s=fs.max_speed_z_m_s, stream_hz=fs.stream_hz))
        self.session = FollowSession(self.encoder, send, statustext)
        self.gimbal_controller = GimbalController(fs.gimbal)
        # Gimbal following needs an armed vehicle in any mode; vehicle following one of the profile's modes.
        # The target's own coast / lost timers decide whether it may be followed (GateInputs.target_state).
        safety = config.safety or SafetyConfig()
        if config.follow == "gimbal" and safety.allowed_modes == "profile":
            safety = replace(safety, allowed_modes=None)
        self.gate = SafetyGate(safety)
        self.suspended = False   # a ground station took the gimbal: until the next selection
        self.decisions: Counter = Counter()   # gate decisions by reason (summary.json "follow")

    def stop(self, reason: str, now: float, vehicle_hb, boot_ms: int, gimbal_taken: bool = False) -> None:
        """Stop whatever is being sent (the session sends the stop its mode needs)."""
        self.session.stop(reason, now, vehicle_hb, boot_ms, gimbal_taken=gimbal_taken)
        self.gimbal_controller.reset()

    def tick(self, now: float, vehicle_hb, boot_ms: int) -> None:
        """Between frames (a silent camera): the session's own timers."""
        self.session.tick(now, vehicle_hb, boot_ms)

    def on_message(self, msg, own_ids: tuple[int, int], autopilot: tuple[int, int], now: float, vehicle_hb,
                   boot_ms: int) -> None:
        """A ground station taking the gimbal while we follow suspends following until the next selection."""
        from mav.follow import gimbal_takeover

        if self.mode == "off":
            return
        who = gimbal_takeover(msg, own_ids, autopilot)
        if who is not None and (self.session.gimbal_started or self.session.vehicle_started):
            self.suspended = True
            self.stop(f"gimbal taken by {who}", now, vehicle_hb, boot_ms, gimbal_taken=True)

    def selected(self) -> None:
        """The operator selected a target: following may resume."""
        self.suspended = False

    def step(self, status, now: float, *, clock_now: float, vehicle_hb, link_ok: bool, last_attitude: float | None,
             last_gimbal: float | None, pose, home, global_position: Callable, boot_ms: int) -> None:
        """One frame (module docstring). ``now``: the frame's run time; ``clock_now``: the run
        clock (the session's timers); ``pose``: the frame's CameraPose or None; ``home``: the
        geolocation's origin (lat, lon, alt) or None; ``global_position(pose)``: the vehicle's NED
        position in the geolocation's frame."""
        from mav.follow import FollowBeacon, GateInputs, GimbalRateCommand, VelocitySetpoint

        if self.mode == "off" or not self.geometry:
            return
        session = self.session
        decision = self.gate.check(GateInputs(not self.suspended, link_ok, vehicle_hb, last_attitude,
                                              status.state.value), now)
        self.decisions[decision.reason.name] += 1
        if not session.apply(decision, clock_now, vehicle_hb, boot_ms):
            self.gimbal_controller.reset()
            return
        t, fix = status.track, status.fix
        if self.mode == "gimbal":
            c = self.camera
            stamps = [v for v in (last_attitude, last_gimbal) if v is not None]
            age = now - min(stamps) if stamps else math.inf   # the older of vehicle and gimbal attitude
            if pose is None or age > self.settings.gimbal.max_pose_age_s:
                session.hold(now, boot_ms)             # no motor command from a stale pose
                self.gimbal_controller.reset()
                return
            centre = np.array([(t.xyxy[0] + t.xyxy[2]) / 2, (t.xyxy[1] + t.xyxy[3]) / 2])
            pitch_rate, yaw_rate = self.gimbal_controller.rates(centre, c.fx, c.fy, c.cx, c.cy,
                                                                pose.camera_rotation(c), clock_now)
            session.gimbal(GimbalRateCommand(pitch_rate, yaw_rate), now)
        elif fix is not None and home is not None:
            vel = np.asarray(status.velocity, float)     # the target's filter: reset on every selection, bounded
            if decision.output == "beacon":            # the autopilot flies to the beacon itself
                lat, lon, alt = ned_to_geodetic(*fix.position_ned, *home)
                vel_ned = tuple(float(v) if np.isfinite(v) else math.nan for v in vel)
                session.beacon(FollowBeacon(float(lat), float(lon), float(alt), vel_ned=vel_ned, time_boot_ms=boot_ms), now)
                return
            if pose is not None and pose.position_ned is not None and np.all(np.isfinite(vel)):
                v = follow_velocity(fix.position_ned, vel, global_position(pose), self.settings.vehicle)
                session.velocity(VelocitySetpoint(*v, time_boot_ms=boot_ms), now)
