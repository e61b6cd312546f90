"""What every controller of the app offers (``docs/baselines.md``): one interface for the
paper's law and the baselines it is compared with.

A controller is stateful and pure: ``step(state, ref, dt_s, adapt)`` returns the command
(:class:`~offboard.types.TorqueCommand` or :class:`~offboard.types.RateCommand`, as
``params.output`` says) and a :class:`ControllerStatus`; ``adapt`` False (on the ground)
freezes whatever the law learns or integrates; ``raise_mass(m_kg)`` is the take-off's
thrust ramp (a vehicle heavier than the estimate, still on the ground). ``params`` is the mission's
:class:`~offboard.control.backstepping.ControllerParams` (output, rate, g, mass range, rate
clip: what the runner, the offline simulator and the summary read); ``est`` is in the
backstepping layout (``Delta1, b1, Delta2, b2, beta``) so that the runner's finiteness check
and latency predictor read every law alike.

The baselines fill the status fields they do not have so that ``flight.csv`` keeps its
meaning: ``z1`` position error, ``z2`` velocity error, ``z0`` the attitude error, ``z20``
the rate error (SE(3)) or the velocity integrator (cascade), ``z3`` zero, ``m_hat_kg`` the
mass the law flies with (the nominal one, or the cascade's integrator-implied mass),
``b1_hat_m_s2`` the disturbance it compensates, ``j_hat_kg_m2`` the nominal inertia, the
thrust bounds the law's own (inf where it has none), ``vdot_rhs`` 0.
"""

from __future__ import annotations

import math
from typing import Protocol

from offboard.control.backstepping import ControllerParams, ControllerStatus, Estimates
from offboard.types import RateCommand, Reference, TorqueCommand, Vec3, VehicleState

__all__ = ["Command", "Controller", "ControllerStatus", "clip_rates", "finite_command",
           "nominal_estimates"]

Command = TorqueCommand | RateCommand


class Controller(Protocol):
    """``step(state, ref, dt_s, adapt) -> (command, status)``; see the module docstring."""

    @property
    def params(self) -> ControllerParams: ...

    @property
    def est(self) -> tuple[float, ...]: ...

    def step(self, state: VehicleState, ref: Reference, dt_s: float, adapt: bool = True
             ) -> tuple[Command, ControllerStatus]: ...

    def reset(self) -> None: ...

    def raise_mass(self, m_kg: float) -> None:
        """Fly with at least ``m_kg`` from now on (inside the law's mass bounds): a
        take-off that needed more thrust than the estimate gave (``docs/takeoff.md``).
        Laws that fly a fixed nominal mass ignore it."""
        ...


def nominal_estimates(m_kg: float, j_kg_m2: Vec3, b_m_s2: Vec3 = (0.0, 0.0, 0.0)
                      ) -> Estimates:
    """``est`` of a law that flies with the mass ``m_kg``, the inertia ``j_kg_m2`` and
    compensates the disturbance ``b_m_s2``, in the backstepping layout."""
    d = 1.0 / m_kg
    bx, by, bz = b_m_s2
    return (d, bx, by, bz, d, bx, by, bz, -1.0 / j_kg_m2[1], 1.0 / j_kg_m2[0])


def clip_rates(w: Vec3, lim: Vec3) -> Vec3:
    """Each body rate clipped to ``[-lim_i, lim_i]``."""
    return (max(-lim[0], min(lim[0], w[0])), max(-lim[1], min(lim[1], w[1])),
            max(-lim[2], min(lim[2], w[2])))


def finite_command(cmd: Command) -> bool:
    """Every number of the command finite."""
    rest = cmd.omega_frd_rad_s if isinstance(cmd, RateCommand) else cmd.torque_frd_nm
    return all(math.isfinite(v) for v in (cmd.thrust_n, *rest))
