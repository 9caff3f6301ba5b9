"""Nonlinear dynamics of body 1 + a hinged appendage, from first principles (no small angles).

Generalised speeds u = [w (body 1 rates in body 1 axes), beta_dot]. With d(beta) the vector from body 1's
to body 2's centre of mass and m the reduced mass, the kinetic energy about the system centre of mass is
T = 1/2 u^T M(beta) u with

    M_ww = I1 + C I2 C^T + m (|d|^2 E - d d^T),   m_wb = C I2 C^T e_x + m d x d_beta,
    J*   = e_x^T C I2 C^T e_x + m |d_beta|^2      (C = R_x(beta), d_beta = dd/dbeta = e_x x C R2).

The equations are the Euler-Poincare equations for the attitude and Lagrange's for beta:

    d/dt(dT/dw) + w x dT/dw = tau,      d/dt(dT/dbeta_dot) - dT/dbeta = Q_beta,

dT/dw = H (angular momentum about the system c.m., body 1 axes). A force F on body 1 at a point a (from
body 1's c.m.; a burn) sits at a - mu2 d from the system c.m.: it exerts the torque (a - mu2 d) x F and
the hinge force Q_beta = -mu2 F . d_beta (mu2 = m2/(m1+m2)). At beta = 0 the latter is the paper's TAL
torque -m2 R2y Vdot_z (Eq. 47), which here comes out of the physics; a thrust line through the system
c.m. (a = mu2 d(0)) adds no body torque, an offset one adds the BFT of a c.m. misalignment.
The hinge torque is -K beta - b beta_dot + stiction + any applied hinge torque.

Stiction is a stick-slip model: while stuck (beta_dot = 0) the hinge carries whatever torque keeps
beta_ddot = 0 as long as it stays below T_ST; it breaks free above. While slipping the friction torque is
-T_ST sign(beta_dot); a zero crossing of beta_dot inside a step is located by bisection, then the stick
test decides. Lockout holds the hinge rigidly (stuck with unlimited stiction).

The kernel is fixed-step RK4, compiled with numba. State x (11): quaternion body 1 -> inertial
(scalar first, 4), w (3, rad/s), beta (rad), beta_dot (rad/s), energy dissipated by the dashpot (J),
energy dissipated by friction (J).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from nutmon.sim.model.spacecraft import Body1, Body2

__all__ = [
    "MODE_NAMES",
    "N_STATE",
    "Geometry",
    "Trajectory",
    "angular_momentum_body",
    "batch_outputs",
    "body_parameters",
    "initial_state",
    "make_inputs",
    "mass_matrix_ww",
    "mechanical_energy",
    "propagate",
    "quaternion_to_matrix",
    "simulate",
    "system_cm_point",
]

# Parameter vector layout (float64): masses, inertias (row-major), hinge point, R2.
_M1, _M2, _I1, _I2, _HP, _R2, N_PARAMS = 0, 1, 2, 11, 20, 23, 26
# Input vector layout (constant over a segment).
IN_K, IN_B, IN_TST, IN_TAU, IN_F, IN_TH, IN_FP, N_INPUTS = 0, 1, 2, 3, 6, 9, 10, 13
# Hinge modes.
SLIP, STUCK, LOCKED = 0, 1, 2
MODE_NAMES = ("slip", "stuck", "locked")
N_STATE = 11
_BISECT_STEPS = 24  # 2^-24 of a step: ~3 ns at dt = 0.05 s


def body_parameters(body1: Body1, body2: Body2) -> np.ndarray:
    """Pack the two bodies into the kernel's parameter vector.

    The kernel relies on the paper's restrictions: body 2's inertia diagonal (D1, R1, R4) and
    R2 = [0, R2y, 0] (R2, R3); a validated `Spacecraft` always has them."""
    I2 = np.asarray(body2.inertia, dtype=float)
    if np.any(np.diag(np.diag(I2)) != I2) or body2.cm_from_hinge[0] != 0 or body2.cm_from_hinge[2] != 0:
        raise ValueError("body 2 must have a diagonal inertia and R2 = [0, R2y, 0] (paper R1-R4)")
    p = np.zeros(N_PARAMS)
    p[_M1] = body1.mass
    p[_M2] = body2.mass
    p[_I1 : _I1 + 9] = np.asarray(body1.inertia, dtype=float).ravel()
    p[_I2 : _I2 + 9] = np.asarray(body2.inertia, dtype=float).ravel()
    p[_HP : _HP + 3] = body1.hinge_position
    p[_R2 : _R2 + 3] = body2.cm_from_hinge
    return p


def make_inputs(
    K: float,
    b: float,
    stiction_torque: float = 0.0,
    torque: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    force: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
    hinge_torque: float = 0.0,
    force_point: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Inputs constant over a segment: K (N m/rad), b (N m s/rad), T_ST (N m), body torque on body 1
    (N m, body 1 axes), force on body 1 (N, body 1 axes) applied at force_point (m, from body 1's c.m.,
    body 1 axes), applied hinge torque (N m)."""
    u = np.zeros(N_INPUTS)
    u[IN_K], u[IN_B], u[IN_TST] = K, b, stiction_torque
    u[IN_TAU : IN_TAU + 3] = torque
    u[IN_F : IN_F + 3] = force
    u[IN_TH] = hinge_torque
    u[IN_FP : IN_FP + 3] = force_point
    return u


def system_cm_point(body1: Body1, body2: Body2) -> np.ndarray:
    """Where the system centre of mass is (beta = 0), from body 1's c.m. in body 1 axes, m: the point a
    c.m.-aligned thruster's line of thrust goes through."""
    mu2 = body2.mass / (body1.mass + body2.mass)
    return mu2 * (np.asarray(body1.hinge_position, dtype=float) + body2.R2)


class Geometry(NamedTuple):
    """The mass-matrix blocks at one beta and their beta-derivatives (kg m^2, kg m^2/rad), body 1 axes:
    M_ww (6 entries), m_wb (3), J* (Js), dM_ww/dbeta (6), dm_wb/dbeta (3), the vector d from body 1's
    c.m. to body 2's (m) and its beta-derivative (y, z), and mu2 = m2/(m1 + m2)."""

    Mxx: float
    Myy: float
    Mzz: float
    Mxy: float
    Mxz: float
    Myz: float
    mbx: float
    mby: float
    mbz: float
    Js: float
    dMxx: float
    dMyy: float
    dMzz: float
    dMxy: float
    dMxz: float
    dMyz: float
    dmbx: float
    dmby: float
    dmbz: float
    dx: float
    dy: float
    dz: float
    dby: float
    dbz: float
    mu2: float


@njit(cache=True, inline="always")
def _geometry(p: np.ndarray, beta: float) -> Geometry:
    """The mass-matrix blocks and their beta-derivatives, as scalars (no allocation).

    Body 2's inertia is diagonal and R2 = [0, R2y, 0] (R1-R4, enforced by `body_parameters`), so
    C I2 C^T has the closed form below."""
    m1, m2 = p[_M1], p[_M2]
    m = m1 * m2 / (m1 + m2)
    c, s = np.cos(beta), np.sin(beta)
    a, bb, cc = p[_I2], p[_I2 + 4], p[_I2 + 8]
    R = p[_R2 + 1]
    dx = p[_HP]
    dy = p[_HP + 1] + c * R
    dz = p[_HP + 2] + s * R
    dd = dx * dx + dy * dy + dz * dz
    # d_beta = (0, -s R, c R), d_beta_beta = (0, -c R, -s R)
    dby, dbz = -s * R, c * R
    ddb = dy * dby + dz * dbz
    i2yy = bb * c * c + cc * s * s
    i2zz = bb * s * s + cc * c * c
    i2yz = (bb - cc) * c * s
    Mxx = p[_I1] + a + m * (dd - dx * dx)
    Myy = p[_I1 + 4] + i2yy + m * (dd - dy * dy)
    Mzz = p[_I1 + 8] + i2zz + m * (dd - dz * dz)
    Mxy = p[_I1 + 1] - m * dx * dy
    Mxz = p[_I1 + 2] - m * dx * dz
    Myz = p[_I1 + 5] + i2yz - m * dy * dz
    mbx = a + m * (dy * dbz - dz * dby)
    mby = -m * dx * dbz
    mbz = m * dx * dby
    Js = a + m * R * R
    dMxx = m * 2.0 * ddb
    dMyy = 2.0 * (cc - bb) * c * s + m * (2.0 * ddb - 2.0 * dy * dby)
    dMzz = 2.0 * (bb - cc) * c * s + m * (2.0 * ddb - 2.0 * dz * dbz)
    dMxy = -m * dx * dby
    dMxz = -m * dx * dbz
    dMyz = (bb - cc) * (c * c - s * s) - m * (dby * dz + dy * dbz)
    # d x d_beta_beta, d_beta_beta = (0, -c R, -s R)
    dmbx = m * (dy * (-s * R) - dz * (-c * R))
    dmby = m * dx * s * R
    dmbz = -m * dx * c * R
    return Geometry(
        Mxx,
        Myy,
        Mzz,
        Mxy,
        Mxz,
        Myz,
        mbx,
        mby,
        mbz,
        Js,
        dMxx,
        dMyy,
        dMzz,
        dMxy,
        dMxz,
        dMyz,
        dmbx,
        dmby,
        dmbz,
        dx,
        dy,
        dz,
        dby,
        dbz,
        m2 / (m1 + m2),
    )


@njit(cache=True, inline="always")
def _sym_apply(xx, yy, zz, xy, xz, yz, v0, v1, v2):
    return (xx * v0 + xy * v1 + xz * v2, xy * v0 + yy * v1 + yz * v2, xz * v0 + yz * v1 + zz * v2)


@njit(cache=True, inline="always")
def _sym_solve(xx, yy, zz, xy, xz, yz, b0, b1, b2):
    """Solve a symmetric 3x3 system by its adjugate."""
    c00 = yy * zz - yz * yz
    c01 = xz * yz - xy * zz
    c02 = xy * yz - xz * yy
    c11 = xx * zz - xz * xz
    c12 = xy * xz - xx * yz
    c22 = xx * yy - xy * xy
    det = xx * c00 + xy * c01 + xz * c02
    return (
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    )


@njit(cache=True)
def _accelerations(p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool):
    """(w_dot x, y, z, beta_ddot, hinge torque needed to hold beta_ddot = 0).

    held: beta_dot = beta_ddot = 0 (stuck or locked hinge)."""
    g = _geometry(p, x[7])
    w0, w1, w2 = x[4], x[5], x[6]
    bdot = x[8]
    Hx, Hy, Hz = _sym_apply(g.Mxx, g.Myy, g.Mzz, g.Mxy, g.Mxz, g.Myz, w0, w1, w2)
    Hx += g.mbx * bdot
    Hy += g.mby * bdot
    Hz += g.mbz * bdot
    Fx, Fy, Fz = inp[IN_F], inp[IN_F + 1], inp[IN_F + 2]
    # the force acts at force_point on body 1, which sits at force_point - mu2 d from the system c.m.
    rx = inp[IN_FP] - g.mu2 * g.dx
    ry = inp[IN_FP + 1] - g.mu2 * g.dy
    rz = inp[IN_FP + 2] - g.mu2 * g.dz
    tx = inp[IN_TAU] + ry * Fz - rz * Fy
    ty = inp[IN_TAU + 1] + rz * Fx - rx * Fz
    tz = inp[IN_TAU + 2] + rx * Fy - ry * Fx
    gx, gy, gz = _sym_apply(g.dMxx, g.dMyy, g.dMzz, g.dMxy, g.dMxz, g.dMyz, w0, w1, w2)  # dM_ww w
    dmw = g.dmbx * w0 + g.dmby * w1 + g.dmbz * w2
    fwx = tx - (w1 * Hz - w2 * Hy) - (gx + g.dmbx * bdot) * bdot
    fwy = ty - (w2 * Hx - w0 * Hz) - (gy + g.dmby * bdot) * bdot
    fwz = tz - (w0 * Hy - w1 * Hx) - (gz + g.dmbz * bdot) * bdot
    dT_dbeta = 0.5 * (w0 * gx + w1 * gy + w2 * gz) + bdot * dmw
    q_beta = -inp[IN_K] * x[7] - inp[IN_B] * bdot + inp[IN_TH] - g.mu2 * (Fy * g.dby + Fz * g.dbz)
    f_b = q_beta - dmw * bdot + dT_dbeta
    ax, ay, az = _sym_solve(g.Mxx, g.Myy, g.Mzz, g.Mxy, g.Mxz, g.Myz, fwx, fwy, fwz)
    hold = g.mbx * ax + g.mby * ay + g.mbz * az - f_b
    if held:
        return ax, ay, az, 0.0, hold
    # Schur complement on beta: (J* - m^T M^-1 m) beta_ddot = f_b + friction - m^T M^-1 f_w
    cx, cy, cz = _sym_solve(g.Mxx, g.Myy, g.Mzz, g.Mxy, g.Mxz, g.Myz, g.mbx, g.mby, g.mbz)
    beta_dd = (f_b + friction - (g.mbx * ax + g.mby * ay + g.mbz * az)) / (
        g.Js - (g.mbx * cx + g.mby * cy + g.mbz * cz)
    )
    return ax - cx * beta_dd, ay - cy * beta_dd, az - cz * beta_dd, beta_dd, hold


@njit(cache=True)
def _deriv(
    p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool, out: np.ndarray
) -> None:
    """x' into out (no allocation)."""
    wdx, wdy, wdz, beta_dd, _ = _accelerations(p, x, inp, friction, held)
    q0, q1, q2, q3 = x[0], x[1], x[2], x[3]
    w0, w1, w2 = x[4], x[5], x[6]
    # q_dot = 1/2 q (x) [0, w]
    out[0] = 0.5 * (-q1 * w0 - q2 * w1 - q3 * w2)
    out[1] = 0.5 * (q0 * w0 + q2 * w2 - q3 * w1)
    out[2] = 0.5 * (q0 * w1 + q3 * w0 - q1 * w2)
    out[3] = 0.5 * (q0 * w2 + q1 * w1 - q2 * w0)
    out[4] = wdx
    out[5] = wdy
    out[6] = wdz
    if held:
        out[7] = 0.0
        out[8] = 0.0
        out[9] = 0.0
        out[10] = 0.0
    else:
        bdot = x[8]
        out[7] = bdot
        out[8] = beta_dd
        out[9] = inp[IN_B] * bdot * bdot
        out[10] = -friction * bdot


@njit(cache=True)
def _rk4(p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool, h: float) -> np.ndarray:
    k1 = np.empty(N_STATE)
    k2 = np.empty(N_STATE)
    k3 = np.empty(N_STATE)
    k4 = np.empty(N_STATE)
    tmp = np.empty(N_STATE)
    _deriv(p, x, inp, friction, held, k1)
    for i in range(N_STATE):
        tmp[i] = x[i] + 0.5 * h * k1[i]
    _deriv(p, tmp, inp, friction, held, k2)
    for i in range(N_STATE):
        tmp[i] = x[i] + 0.5 * h * k2[i]
    _deriv(p, tmp, inp, friction, held, k3)
    for i in range(N_STATE):
        tmp[i] = x[i] + h * k3[i]
    _deriv(p, tmp, inp, friction, held, k4)
    y = np.empty(N_STATE)
    for i in range(N_STATE):
        y[i] = x[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    norm = np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3])
    for i in range(4):
        y[i] /= norm
    return y


@njit(cache=True)
def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@njit(cache=True)
def _step(p: np.ndarray, x: np.ndarray, mode: int, inp: np.ndarray, h: float):
    """One step of the hybrid system; returns (new state, new mode)."""
    t_st = inp[IN_TST]
    direction = _sign(x[8])
    if mode == SLIP and direction == 0.0:
        # at rest while slipping: stick if stiction can hold, else move the way the torque pushes
        hold = _accelerations(p, x, inp, 0.0, True)[4]
        if abs(hold) <= t_st:
            mode = STUCK
        else:
            direction = -_sign(hold)
    if mode != SLIP:
        y = _rk4(p, x, inp, 0.0, True, h)
        y[8] = 0.0
        if mode == STUCK:
            hold = _accelerations(p, y, inp, 0.0, True)[4]
            if abs(hold) > t_st:
                return y, SLIP  # breaks free; the next step starts the motion
        return y, mode
    friction = -t_st * direction
    y = _rk4(p, x, inp, friction, False, h)
    if t_st > 0.0 and _sign(y[8]) != direction:
        # beta_dot reached zero inside the step: bisect for the instant, then decide stick or slip
        lo, hi = 0.0, h
        for _ in range(_BISECT_STEPS):
            mid = 0.5 * (lo + hi)
            if _sign(_rk4(p, x, inp, friction, False, mid)[8]) == direction:
                lo = mid
            else:
                hi = mid
        z = _rk4(p, x, inp, friction, False, hi)
        z[8] = 0.0
        rest = h - hi
        hold = _accelerations(p, z, inp, 0.0, True)[4]
        if abs(hold) <= t_st:
            if rest > 0.0:
                z = _rk4(p, z, inp, 0.0, True, rest)
                z[8] = 0.0
            return z, STUCK
        if rest > 0.0:
            z = _rk4(p, z, inp, t_st * _sign(hold), False, rest)
        return z, SLIP
    return y, SLIP


@njit(cache=True)
def propagate(
    p: np.ndarray, x0: np.ndarray, mode0: int, inp: np.ndarray, dt: float, n_steps: int, stride: int
):
    """Integrate n_steps of dt with constant inputs; record every stride-th state (after the step).

    Returns (states (n_steps // stride, 11), modes (n_steps // stride,), final state, final mode)."""
    n_out = n_steps // stride
    out = np.empty((n_out, N_STATE))
    modes = np.empty(n_out, dtype=np.int64)
    x = x0.copy()
    mode = mode0
    k = 0
    for i in range(n_steps):
        x, mode = _step(p, x, mode, inp, dt)
        if (i + 1) % stride == 0 and k < n_out:
            out[k] = x
            modes[k] = mode
            k += 1
    return out, modes, x, mode


@njit(cache=True)
def angular_momentum_body(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """H about the system c.m., body 1 axes, kg m^2/s."""
    g = _geometry(p, x[7])
    h = _sym_apply(g.Mxx, g.Myy, g.Mzz, g.Mxy, g.Mxz, g.Myz, x[4], x[5], x[6])
    return np.array([h[0] + g.mbx * x[8], h[1] + g.mby * x[8], h[2] + g.mbz * x[8]])


@njit(cache=True)
def mechanical_energy(p: np.ndarray, x: np.ndarray, K: float) -> float:
    """T + U about the system c.m. (rotation + relative translation + spring), J."""
    g = _geometry(p, x[7])
    w0, w1, w2, bdot = x[4], x[5], x[6], x[8]
    mw = _sym_apply(g.Mxx, g.Myy, g.Mzz, g.Mxy, g.Mxz, g.Myz, w0, w1, w2)
    return (
        0.5 * (w0 * mw[0] + w1 * mw[1] + w2 * mw[2])
        + bdot * (g.mbx * w0 + g.mby * w1 + g.mbz * w2)
        + 0.5 * g.Js * bdot * bdot
        + 0.5 * K * x[7] ** 2
    )


def mass_matrix_ww(p: np.ndarray, beta: float) -> np.ndarray:
    """M_ww(beta), the 3x3 inertia of the whole craft about the system c.m. with the hinge held, kg m^2."""
    g = _geometry(p, beta)
    return np.array([[g.Mxx, g.Mxy, g.Mxz], [g.Mxy, g.Myy, g.Myz], [g.Mxz, g.Myz, g.Mzz]])


@njit(cache=True)
def batch_outputs(p: np.ndarray, states: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H about the system c.m. in body 1 axes (n, 3) and mechanical energy (n,) for many states."""
    n = states.shape[0]
    h = np.empty((n, 3))
    e = np.empty(n)
    for i in range(n):
        h[i] = angular_momentum_body(p, states[i])
        e[i] = mechanical_energy(p, states[i], K[i])
    return h, e


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> inertial of a scalar-first unit quaternion (..., 4) -> (..., 3, 3)."""
    q0, q1, q2, q3 = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (q2**2 + q3**2), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)], -1),
            np.stack([2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1**2 + q3**2), 2 * (q2 * q3 - q0 * q1)], -1),
            np.stack([2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1**2 + q2**2)], -1),
        ],
        -2,
    )


@dataclass(frozen=True)
class Trajectory:
    """Recorded states of a nonlinear run: times (s), states (n, 11), hinge modes (n,)."""

    t: np.ndarray
    x: np.ndarray
    mode: np.ndarray

    @property
    def rates(self) -> np.ndarray:
        return self.x[:, 4:7]

    @property
    def beta(self) -> np.ndarray:
        return self.x[:, 7]

    @property
    def beta_rate(self) -> np.ndarray:
        return self.x[:, 8]


def initial_state(
    rates: tuple[float, float, float] | np.ndarray,
    beta: float = 0.0,
    beta_rate: float = 0.0,
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
) -> np.ndarray:
    """A state vector from body 1 rates (rad/s), hinge angle (rad) and rate (rad/s), attitude."""
    x = np.zeros(N_STATE)
    x[0:4] = np.asarray(quaternion, dtype=float) / np.linalg.norm(quaternion)
    x[4:7] = rates
    x[7] = beta
    x[8] = beta_rate
    return x


def simulate(
    p: np.ndarray,
    x0: np.ndarray,
    inp: np.ndarray,
    duration: float,
    dt: float = 0.05,
    output_every: int = 1,
    mode: int = SLIP,
) -> Trajectory:
    """Integrate with constant inputs for duration (s) at step dt (s); record every output_every steps.

    The returned trajectory starts with the initial state at t = 0."""
    n_steps = round(duration / dt)
    states, modes, _, _ = propagate(p, x0, mode, inp, dt, n_steps, output_every)
    t = np.arange(len(states) + 1) * dt * output_every
    return Trajectory(t, np.vstack([x0, states]), np.concatenate([[mode], modes]))
