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

import numpy as np
from numba import njit

from nutmon.sim.spacecraft import Body1, Body2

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
    """Pack the two bodies into the kernel's parameter vector."""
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


@njit(cache=True)
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _geometry(p: np.ndarray, beta: float):
    """M_ww, m_wb, J*, their beta-derivatives, d and d_beta at hinge angle beta."""
    m1, m2 = p[_M1], p[_M2]
    m = m1 * m2 / (m1 + m2)
    c, s = np.cos(beta), np.sin(beta)
    C = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    I1 = p[_I1 : _I1 + 9].reshape(3, 3)
    I2 = p[_I2 : _I2 + 9].reshape(3, 3)
    I2B = C @ I2 @ C.T
    X = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # skew(e_x)
    dI2B = X @ I2B - I2B @ X
    CR2 = C @ p[_R2 : _R2 + 3]
    d = p[_HP : _HP + 3] + CR2
    d_b = np.array([0.0, -CR2[2], CR2[1]])  # e_x x C R2
    d_bb = np.array([0.0, -CR2[1], -CR2[2]])  # e_x x (e_x x C R2)
    E = np.eye(3)
    Mww = I1 + I2B + m * (np.dot(d, d) * E - np.outer(d, d))
    dMww = dI2B + m * (2.0 * np.dot(d, d_b) * E - np.outer(d_b, d) - np.outer(d, d_b))
    mwb = I2B[:, 0] + m * _cross(d, d_b)
    dmwb = dI2B[:, 0] + m * _cross(d, d_bb)
    Js = I2B[0, 0] + m * np.dot(d_b, d_b)
    dJs = dI2B[0, 0] + 2.0 * m * np.dot(d_b, d_bb)
    return Mww, mwb, Js, dMww, dmwb, dJs, d, d_b


@njit(cache=True)
def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3x3 linear solve by Cramer's rule (A symmetric positive definite here)."""
    det = (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )
    x = np.empty(3)
    for k in range(3):
        Ak = A.copy()
        Ak[:, k] = b
        x[k] = (
            Ak[0, 0] * (Ak[1, 1] * Ak[2, 2] - Ak[1, 2] * Ak[2, 1])
            - Ak[0, 1] * (Ak[1, 0] * Ak[2, 2] - Ak[1, 2] * Ak[2, 0])
            + Ak[0, 2] * (Ak[1, 0] * Ak[2, 1] - Ak[1, 1] * Ak[2, 0])
        ) / det
    return x


@njit(cache=True)
def _forces(p: np.ndarray, x: np.ndarray, inp: np.ndarray):
    """Right-hand sides f_w (3) and f_b (without friction), and the mass-matrix blocks."""
    w = x[4:7]
    beta, bdot = x[7], x[8]
    Mww, mwb, Js, dMww, dmwb, dJs, d, d_b = _geometry(p, beta)
    mu2 = p[_M2] / (p[_M1] + p[_M2])
    F = inp[IN_F : IN_F + 3]
    H = Mww @ w + mwb * bdot
    # the force acts at force_point on body 1, which sits at force_point - mu2 d from the system c.m.
    tau = inp[IN_TAU : IN_TAU + 3] + _cross(inp[IN_FP : IN_FP + 3] - mu2 * d, F)
    f_w = tau - _cross(w, H) - (dMww @ w + dmwb * bdot) * bdot
    dT_dbeta = 0.5 * np.dot(w, dMww @ w) + bdot * np.dot(dmwb, w) + 0.5 * dJs * bdot * bdot
    q_beta = -inp[IN_K] * beta - inp[IN_B] * bdot + inp[IN_TH] - mu2 * np.dot(F, d_b)
    f_b = q_beta - (np.dot(dmwb, w) + dJs * bdot) * bdot + dT_dbeta
    return f_w, f_b, Mww, mwb, Js


@njit(cache=True)
def _accelerations(p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool):
    """(w_dot, beta_ddot, hinge torque needed to hold beta_ddot = 0). held: beta_dot = beta_ddot = 0."""
    f_w, f_b, Mww, mwb, Js = _forces(p, x, inp)
    if held:
        w_dot = _solve3(Mww, f_w)
        return w_dot, 0.0, np.dot(mwb, w_dot) - f_b
    # Schur complement on beta: (J* - m^T Mww^-1 m) beta_ddot = f_b + friction - m^T Mww^-1 f_w
    a = _solve3(Mww, f_w)
    c = _solve3(Mww, mwb)
    beta_dd = (f_b + friction - np.dot(mwb, a)) / (Js - np.dot(mwb, c))
    w_dot = a - c * beta_dd
    return w_dot, beta_dd, np.dot(mwb, a) - f_b


@njit(cache=True)
def _deriv(p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool) -> np.ndarray:
    w = x[4:7]
    w_dot, beta_dd, _ = _accelerations(p, x, inp, friction, held)
    q0, q1, q2, q3 = x[0], x[1], x[2], x[3]
    dx = np.empty(N_STATE)
    # q_dot = 1/2 q (x) [0, w]
    dx[0] = 0.5 * (-q1 * w[0] - q2 * w[1] - q3 * w[2])
    dx[1] = 0.5 * (q0 * w[0] + q2 * w[2] - q3 * w[1])
    dx[2] = 0.5 * (q0 * w[1] + q3 * w[0] - q1 * w[2])
    dx[3] = 0.5 * (q0 * w[2] + q1 * w[1] - q2 * w[0])
    dx[4:7] = w_dot
    if held:
        dx[7] = 0.0
        dx[8] = 0.0
        dx[9] = 0.0
        dx[10] = 0.0
    else:
        bdot = x[8]
        dx[7] = bdot
        dx[8] = beta_dd
        dx[9] = inp[IN_B] * bdot * bdot
        dx[10] = -friction * bdot
    return dx


@njit(cache=True)
def _rk4(p: np.ndarray, x: np.ndarray, inp: np.ndarray, friction: float, held: bool, h: float) -> np.ndarray:
    k1 = _deriv(p, x, inp, friction, held)
    k2 = _deriv(p, x + 0.5 * h * k1, inp, friction, held)
    k3 = _deriv(p, x + 0.5 * h * k2, inp, friction, held)
    k4 = _deriv(p, x + h * k3, inp, friction, held)
    y = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    y[0:4] = y[0:4] / np.sqrt(np.dot(y[0:4], y[0:4]))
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
        _, _, hold = _accelerations(p, x, inp, 0.0, True)
        if abs(hold) <= t_st:
            mode = STUCK
        else:
            direction = -_sign(hold)
    if mode != SLIP:
        y = _rk4(p, x, inp, 0.0, True, h)
        y[8] = 0.0
        if mode == STUCK:
            _, _, hold = _accelerations(p, y, inp, 0.0, True)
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
        _, _, hold = _accelerations(p, z, inp, 0.0, True)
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
    Mww, mwb, _, _, _, _, _, _ = _geometry(p, x[7])
    return Mww @ x[4:7] + mwb * x[8]


@njit(cache=True)
def mechanical_energy(p: np.ndarray, x: np.ndarray, K: float) -> float:
    """T + U about the system c.m. (rotation + relative translation + spring), J."""
    Mww, mwb, Js, _, _, _, _, _ = _geometry(p, x[7])
    w = x[4:7]
    bdot = x[8]
    return 0.5 * np.dot(w, Mww @ w) + bdot * np.dot(mwb, w) + 0.5 * Js * bdot * bdot + 0.5 * K * x[7] ** 2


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
