"""The rigid-body sliding-mode controller of the spherical arm (Chapter 3, Sec. 3.4), as a pure step.

Mastory, C. G., PhD dissertation, Wayne State University, 2014, Sec. 3.4.  The controller sees only the
rigid-body degrees of freedom of the arm: the reduced model of Eq. 3-28,
    x^R = (theta_1, r, theta_1', r'),   x^R' = f^R(x^R) + B^R(x^R) u_c,   u_c = (T_1, F),
with the nominal model of Eq. 3-29 (fhat^R = 0 in Tables 3-4 and 3-5) and, per joint i = 1, 2
(1: the revolute joint about k_1, theta_1 in rad; 2: the prismatic joint, r in m, the link protruding
2 r), the same law as Chapter 2's and Chapter 4's SMCs (``supervisor.controllers.sliding_law``):
    b_hat_i = sqrt(b_min b_max),  beta_i = sqrt(b_max / b_min)                          (3-30)
    x~ = x - x_d,   s_Ci = x~' + lambda_i x~                                           (3-31)
    u_eq = (xd'' - fhat_i - lambda_i x~') / b_hat_i         (s_Ci' = 0 on the nominal model)
    k_Ci = beta_i (F_i + eta_Ci) + |beta_i - 1| |fhat_i + lambda_i x~' - xd''|          (3-33)
    u_Ci = u_eq - (k_Ci / b_hat_i) sat(s_Ci / phi_Ci)                                   (3-32, sat for sgn)
Table 3-4 (simulation) and Table 3-5 (experiment) are ``TABLE_3_4`` and ``TABLE_3_5``.  The
dissertation gives no actuator limits; the outputs are unbounded unless ``output_max`` is set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

from common.records import Record
from supervisor.controllers import SmcOutput, sliding_law


@dataclass(frozen=True, slots=True)
class JointSmcParams:
    """One joint's row of Table 3-4 / 3-5 (units of its coordinate: rad or m, per s^2 for F)."""

    lambda_: float = field(default=10.0, metadata={"range": (0.0, 1e4)})
    eta: float = field(default=10.0, metadata={"range": (0.0, 1e6)})
    model_error_bound: float = field(default=200.0, metadata={"range": (0.0, 1e6)})  # F^R_{i+2}
    b_min: float = 1.0
    b_max: float = 10.0
    phi: float = field(default=0.001, metadata={"range": (1e-9, 1e6)})
    f_hat: float = 0.0
    output_min: float = -math.inf
    output_max: float = math.inf


@dataclass(frozen=True, slots=True)
class ArmSmcParams:
    """The revolute joint (theta_1: u = T_1, N m) and the prismatic joint (r: u = F, N)."""

    theta: JointSmcParams = field(default_factory=JointSmcParams)
    r: JointSmcParams = field(default_factory=lambda: JointSmcParams(model_error_bound=50.0))


# Table 3-4 (simulation): F^R 200 rad/s^2, 50 m/s^2; b in [1, 10]; lambda 10, 10; phi 0.001; eta 10.
TABLE_3_4 = ArmSmcParams(
    JointSmcParams(lambda_=10.0, eta=10.0, model_error_bound=200.0, phi=0.001),
    JointSmcParams(lambda_=10.0, eta=10.0, model_error_bound=50.0, phi=0.001),
)
# Table 3-5 (experiment): F^R 5 rad/s^2, 2 m/s^2; b in [1, 10]; lambda 100, 5; phi 0.01, 0.001; eta 5, 1.
TABLE_3_5 = ArmSmcParams(
    JointSmcParams(lambda_=100.0, eta=5.0, model_error_bound=5.0, phi=0.01),
    JointSmcParams(lambda_=5.0, eta=1.0, model_error_bound=2.0, phi=0.001),
)


class ArmReference(Record):
    """The desired joint trajectories (theta_1d, r_d) and their first two derivatives."""

    _fields = ("theta", "theta_rate", "theta_accel", "r", "r_rate", "r_accel")
    theta: Final[float]
    theta_rate: Final[float]
    theta_accel: Final[float]
    r: Final[float]
    r_rate: Final[float]
    r_accel: Final[float]

    def __init__(
        self, theta: float, theta_rate: float, theta_accel: float, r: float, r_rate: float, r_accel: float,
    ) -> None:
        self.theta = theta
        self.theta_rate = theta_rate
        self.theta_accel = theta_accel
        self.r = r
        self.r_rate = r_rate
        self.r_accel = r_accel


class ArmMeasurement(Record):
    """What the controller reads: the joint encoders and their rates."""

    _fields = ("theta", "theta_rate", "r", "r_rate")
    theta: Final[float]
    theta_rate: Final[float]
    r: Final[float]
    r_rate: Final[float]

    def __init__(self, theta: float, theta_rate: float, r: float, r_rate: float) -> None:
        self.theta = theta
        self.theta_rate = theta_rate
        self.r = r
        self.r_rate = r_rate


class ArmCommand(Record):
    """u_c = (T_1, F) and each joint's sliding-law terms."""

    _fields = ("torque", "force", "theta", "r")
    torque: Final[float]  # T_1, N m
    force: Final[float]  # F, N (the generalized force on r is 2 F, Eq. 3-12)
    theta: Final[SmcOutput]
    r: Final[SmcOutput]

    def __init__(self, torque: float, force: float, theta: SmcOutput, r: SmcOutput) -> None:
        self.torque = torque
        self.force = force
        self.theta = theta
        self.r = r


def joint_smc(x: float, x_rate: float, x_d: float, x_rate_d: float, x_accel_d: float,
              p: JointSmcParams) -> SmcOutput:
    """Eqs. 3-30..3-33 for one joint."""
    e, ed = x - x_d, x_rate - x_rate_d
    s = ed + p.lambda_ * e  # Eq. 3-31
    return sliding_law(s, p.lambda_ * ed, p.f_hat, x_accel_d, p)[1]


def arm_smc_step(m: ArmMeasurement, ref: ArmReference, p: ArmSmcParams) -> ArmCommand:
    """One control step: the two joints' SMCs are decoupled (Eq. 3-28's B^R is diagonal); no state."""
    th = joint_smc(m.theta, m.theta_rate, ref.theta, ref.theta_rate, ref.theta_accel, p.theta)
    r = joint_smc(m.r, m.r_rate, ref.r, ref.r_rate, ref.r_accel, p.r)
    return ArmCommand(th.u, r.u, th, r)
