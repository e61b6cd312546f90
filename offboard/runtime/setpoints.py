"""One layer from what the app decided to the wire: the state machine's actions
(:meth:`SetpointSender.send_action`) and the controller's setpoint, for both outputs.

* rate output: SET_ATTITUDE_TARGET, attitude ignored, FRD body rates, thrust normalised
  through the vehicle's thrust curve (the fast encoder of :class:`~offboard.link.connection.Link`);
* torque output: SET_ACTUATOR_CONTROL_TARGET group 0, torques normalised by their maxima.

``send`` returns whether the thrust, and any torque, had to be clipped.
"""

from __future__ import annotations

from offboard.config import Mission
from offboard.link.connection import Link
from offboard.link.messages import actuator_setpoint
from offboard.link.protocol import RATES_ONLY_MASK
from offboard.mission.actions import Action, RequestParam, SendCommandLong, SetParam
from offboard.thrustcurve import ThrustCurve
from offboard.types import RateCommand, TorqueCommand

Q_IGNORED = (1.0, 0.0, 0.0, 0.0)  # the attitude field of a rates-only SET_ATTITUDE_TARGET


class SetpointSender:
    """Encodes and sends one setpoint per tick to the mission's target autopilot."""

    def __init__(self, link: Link, mission: Mission) -> None:
        self.link = link
        self.target = (mission.link.target_sysid, mission.link.target_compid)
        self.curve: ThrustCurve | None = None
        self.use(mission)

    def use(self, mission: Mission) -> None:
        """Normalize with ``mission``'s vehicle (again, once the state machine has the
        hover-derived maximum thrust: ``vehicle.thrust_calibration: hover``)."""
        v = mission.vehicle
        self.torque_max_nm = v.torque_max_nm or (1.0, 1.0, 1.0)
        if v.thrust_curve is None and not v.thrust_max_n:
            if getattr(v, "thrust_calibration", "none") == "hover":
                return  # known once the autopilot's hover throttle is read
            raise ValueError("vehicle.thrust_max_n (or vehicle.thrust_curve) is required to "
                             "normalise the thrust")
        self.curve = v.thrust_curve or ThrustCurve(float(v.thrust_max_n or 0.0))

    def send(self, cmd: RateCommand | TorqueCommand, stamp_us: int) -> tuple[bool, bool]:
        """Send ``cmd`` stamped with the state time it answers; (thrust, torque) clipped."""
        if self.curve is None:
            raise RuntimeError("no maximum thrust to normalise with: the hover throttle was "
                               "never read (vehicle.thrust_calibration: hover)")
        if isinstance(cmd, RateCommand):
            u, clipped = self.curve.to_normalized(cmd.thrust_n)
            self.link.send_attitude_target((stamp_us // 1000) & 0xFFFFFFFF, self.target,
                                           RATES_ONLY_MASK, Q_IGNORED, cmd.omega_frd_rad_s, u)
            return clipped, False  # rates go as computed (the controller clips them itself)
        msg, clipped, tq_clipped = actuator_setpoint(self.link.mav, cmd, self.curve,
                                                     self.torque_max_nm, stamp_us, self.target)
        self.link.send(msg)
        return clipped, tq_clipped

    def send_action(self, a: Action) -> None:
        """One action of the state machine: COMMAND_LONG, PARAM_SET or PARAM_REQUEST_READ to
        the target autopilot."""
        mav = self.link.mav
        ts, tc = self.target
        if isinstance(a, SendCommandLong):
            command, params = a.command_long()
            p = [float(x) for x in params] + [0.0] * (7 - len(params))
            self.link.send(mav.command_long_encode(ts, tc, command, a.confirmation, *p[:7]))
        elif isinstance(a, SetParam):
            self.link.send(mav.param_set_encode(ts, tc, a.name.encode(), float(a.value),
                                                a.param_type))
        elif isinstance(a, RequestParam):
            self.link.send(mav.param_request_read_encode(ts, tc, a.name.encode(), -1))
        else:
            raise TypeError(f"unknown action {a!r}")
