"""Value types shared by the pure core.

Frames: inertial NED (z down, gravity is ``+g u3``), body FRD. The paper's
inertial frame has z down and its body frame is the FRD frame of MAVLink, so
its equations map onto these types without sign changes. ``rot_body_to_ned``
is the paper's ``R`` (body to inertial), stored row-major as 9 floats.

Vectors are plain tuples of floats: the control tick runs on them without
numpy (a numpy call on a 3-vector costs about 1 us). The records are
``NamedTuple``s: immutable and typed like frozen dataclasses, but built in a
fraction of the time, which matters on a tick budget of a few microseconds.
"""

from __future__ import annotations

from typing import NamedTuple

Vec3 = tuple[float, float, float]
Mat3 = tuple[float, float, float, float, float, float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
IDENTITY3: Mat3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


class VehicleState(NamedTuple):
    """Rigid-body state as the controller sees it (eqs. 1-2)."""

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    rot_body_to_ned: Mat3
    omega_frd_rad_s: Vec3


class Reference(NamedTuple):
    """Flat outputs of a smooth trajectory (Definition 1: C4, bounded derivatives)."""

    t_s: float
    pos_ned_m: Vec3
    vel_ned_m_s: Vec3 = ZERO3
    acc_ned_m_s2: Vec3 = ZERO3
    jerk_ned_m_s3: Vec3 = ZERO3
    snap_ned_m_s4: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


class TorqueCommand(NamedTuple):
    """Collective thrust along -z_body and body torques (eqs. 13, 18)."""

    thrust_n: float
    torque_frd_nm: Vec3


class RateCommand(NamedTuple):
    """Collective thrust and body-rate setpoint (the SET_ATTITUDE_TARGET payload)."""

    thrust_n: float
    omega_frd_rad_s: Vec3
