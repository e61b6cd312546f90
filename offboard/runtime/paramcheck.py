"""``offboard check MISSION --connect URL``: read the autopilot's parameters, fly nothing.

:func:`read_autopilot` opens the link as ``offboard run`` would (the mission's ids, its
signing key), heartbeats as an onboard controller, waits for the target's HEARTBEAT, asks
once for AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE: its version decides the parameter
names and PX4's failsafe rules), reads the dialect's parameters by name
(:class:`offboard.mission.params.ParamReader`) and derives the facts
(:func:`offboard.autopilot_params.derive`). It sends nothing else: no mode change, no
arming, no stream rates, no PARAM_SET. Every timeout is on one monotonic clock.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

from offboard.autopilot_params import AutopilotFacts, VehicleHint, derive, names_to_read
from offboard.link.connection import Link, mavlink, signing_state_path
from offboard.link.protocol import MSG_AUTOPILOT_VERSION, dialect_of, version_tuple
from offboard.mission.actions import Action, RequestMessage, RequestParam
from offboard.mission.observe import ObservationBuilder
from offboard.mission.params import ParamReader

VERSION_TRIES = 3
VERSION_INTERVAL_S = 1.0
POLL_S = 0.02


@dataclass
class ReadResult:
    """What :func:`read_autopilot` found: ``facts``, or ``why`` it has none."""

    facts: AutopilotFacts | None
    why: str = ""
    dialect: str | None = None
    elapsed_s: float = 0.0
    requests: int = 0


def _send(link: Link, target: tuple[int, int], a: Action) -> None:
    if isinstance(a, RequestParam):
        link.send(link.mav.param_request_read_encode(target[0], target[1], a.name.encode(), -1))
    elif isinstance(a, RequestMessage):
        cmd, p = a.command_long()
        link.send(link.mav.command_long_encode(target[0], target[1], cmd, 0, *p))


def read_autopilot(mission: Any, url: str | None = None, *, signing_key: bytes | None = None,
                   timeout_s: float | None = None) -> ReadResult:
    """Connect to ``url`` (default: the mission's ``link.url``) and read the parameters."""
    ml = mission.link
    url = url or ml.url
    own = (ml.sysid if ml.sysid is not None else ml.target_sysid, ml.compid)
    target = (ml.target_sysid, ml.target_compid)
    link = Link(url, own[0], own[1], signing_key=signing_key, peer=target,
                signing_state=signing_state_path(signing_key, "app") if signing_key else None)
    obs = ObservationBuilder(ml.target_sysid, ml.target_compid, own)
    hb_limit = timeout_s or ml.heartbeat_timeout_s
    t0 = time.monotonic()
    last_hb = -math.inf
    version_sent, version_last = 0, -math.inf
    reader: ParamReader | None = None
    dialect: str | None = None
    version: tuple[int, int, int] | None = None
    try:
        while True:
            now = time.monotonic() - t0
            if now - last_hb >= 1.0:
                link.send(link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink.MAV_STATE_ACTIVE))
                last_hb = now
            for m in link.poll(POLL_S):
                if m.get_srcSystem() == target[0]:
                    obs.observe(m, time.monotonic() - t0)
            now = time.monotonic() - t0
            o = obs.build(now)
            if o.heartbeat is None:
                if now > hb_limit:
                    return ReadResult(None, f"no heartbeat on {url} within {hb_limit:g} s "
                                            f"(from sysid {target[0]}, compid {target[1]})",
                                      elapsed_s=now)
                continue
            if dialect is None:
                hb_d = dialect_of(o.heartbeat.autopilot)
                dialect = mission.autopilot if mission.autopilot != "auto" else hb_d
                if dialect is None:
                    return ReadResult(None, f"unsupported autopilot: the heartbeat reports "
                                            f"MAV_AUTOPILOT {o.heartbeat.autopilot}",
                                      elapsed_s=now)
            out: list[Action] = []
            if reader is None:
                av = o.autopilot_version
                if av is None and version_sent < VERSION_TRIES:
                    if now - version_last >= VERSION_INTERVAL_S:
                        out.append(RequestMessage(MSG_AUTOPILOT_VERSION))
                        version_sent, version_last = version_sent + 1, now
                elif av is None and now - version_last < VERSION_INTERVAL_S:
                    pass  # the last request's answer may still come
                else:
                    if av is not None and av.flight_sw_version:
                        version = version_tuple(av.flight_sw_version)
                    reader = ParamReader(names_to_read(dialect, version))
            if reader is not None and reader.update(now, o.param_values, o.param_errors, out):
                hint = VehicleHint.of_mission(mission, own[0])
                facts = derive(dialect, reader.values, hint, version, reader.names)
                return ReadResult(facts, dialect=dialect, elapsed_s=now,
                                  requests=reader.requests)
            for a in out:
                _send(link, target, a)
    finally:
        link.close()
