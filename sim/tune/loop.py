"""The PID block's discrete loop: its form (:class:`LoopForm`), the closed loop built from it and the plant, and a
fast simulation of piecewise-constant inputs (:func:`simulate`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from ..linearize import Delayed, pid_state_space


# ---------------------------------------------------------------------- the PID block's discretization
@dataclass
class LoopForm:
    """What fixes C(z) besides the gains: the PID block's sample time, N, methods, form and weights."""

    Ts: float
    N: float | None
    integrator: str = "forward_euler"
    filter_method: str = "forward_euler"
    form: str = "parallel"
    b: float = 1.0
    c: float = 1.0
    lower: float = -math.inf
    upper: float = math.inf

    @classmethod
    def of(cls, block, Ts: float) -> "LoopForm":
        return cls(Ts, block.N, block.integrator, block.filter_method, block.form, block.b, block.c,
                   block.lower, block.upper)

    def matrices(self, kp, Ki, Kd, inputs="e"):
        return pid_state_space(kp, Ki, Kd, self.N, self.Ts, self.integrator, self.filter_method, self.b, self.c,
                               inputs)

    def controller(self, kp, Ki, Kd):
        import control
        return control.ss(*self.matrices(kp, Ki, Kd), self.Ts)

    def basis(self, z):
        """C(z) = kp + Ki FI(z) + Kd GD(z): returns (FI, GD) at the complex points z."""
        Ts = self.Ts
        FI = {"forward_euler": Ts / (z - 1), "backward_euler": Ts * z / (z - 1),
              "trapezoidal": Ts / 2 * (z + 1) / (z - 1)}[self.integrator]
        if self.N is None:
            GD = (z - 1) / (Ts * z)
        else:
            FD = {"forward_euler": Ts / (z - 1), "backward_euler": Ts * z / (z - 1),
                  "trapezoidal": Ts / 2 * (z + 1) / (z - 1)}[self.filter_method]
            GD = self.N / (1 + self.N * FD)
        return FI, GD

    def block_gains(self, kp, Ki, Kd) -> tuple[float, float, float]:
        """Parallel gains -> the block's (kp, ki, kd) for its form."""
        if self.form == "ideal":
            if kp == 0:
                raise UserError("the PID block's ideal form cannot hold a design with kp = 0")
            return kp, Ki / kp, Kd / kp
        return kp, Ki, Kd



def _delay_of(P) -> int:
    return P.d if isinstance(P, Delayed) else 0


def closed_loop(P, form: LoopForm, kp, Ki, Kd, input: str = "r"):
    """The discrete closed loop -> (y, u) with the block's setpoint weights; state [plant, controller].

    ``input`` "r": from the reference r; "d": from a load d added to the plant's input (u + d drives the plant, r =
    0), the loop's disturbance response P S."""
    import control
    if isinstance(P, Delayed):
        P = P.realization()          # the delay inside the loop: its shift states are closed-loop states
    Ac, Bc, Cc, Dc = form.matrices(kp, Ki, Kd, inputs="ry")
    Ap, Bp, Cp, Dp = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    dr, dy = Dc[0, 0], Dc[0, 1]
    dp = Dp[0, 0]
    den = 1.0 - dp * dy
    if den == 0:
        raise UserError("the loop has an algebraic loop (plant and controller both have feedthrough)")
    # y = (Cp xp + dp (Cc xc + dr r + d)) / den ; u = Cc xc + dr r + dy y
    Ky_x = np.hstack([Cp, dp * Cc]) / den
    Ku_x = np.hstack([np.zeros_like(Cp), Cc]) + dy * Ky_x
    nx_p = Ap.shape[0]
    A = np.block([[Ap, np.zeros((nx_p, Ac.shape[0]))], [np.zeros((Ac.shape[0], nx_p)), Ac]])
    A = A + np.vstack([Bp @ Ku_x, Bc[:, 1:2] @ Ky_x])
    if input == "r":
        Ky_r = dp * dr / den
        Ku_r = dr + dy * Ky_r
        B = np.vstack([Bp * Ku_r, Bc[:, 0:1] + Bc[:, 1:2] * Ky_r])
        D = np.array([[Ky_r], [Ku_r]])
    elif input == "d":
        Ky_d = dp / den
        Ku_d = dy * Ky_d
        B = np.vstack([Bp * (Ku_d + 1.0), Bc[:, 1:2] * Ky_d])
        D = np.array([[Ky_d], [Ku_d]])
    else:
        raise ValueError(input)
    C = np.vstack([Ky_x, Ku_x])
    return control.ss(A, B, C, D, form.Ts)


def simulate(sys, u) -> np.ndarray:
    """Outputs (n_outputs, n) of the discrete single-input StateSpace ``sys`` from rest under the input ``u``.

    The same numbers as python-control's ``forced_response`` (x_{k+1} = A x_k + B u_k, y_k = C x_k + D u_k), but
    for an input that is piecewise constant (steps: what the tuner simulates) without a Python step per sample:
    over a run where u = v the augmented state z = [x; 1] obeys z_{k+1} = M z_k with M = [[A, B v], [0, 1]]. The
    first m = 256 states of a run are stepped one by one; every later block of m is the block before it times
    M^m (by repeated squaring), one matrix product per block. A loop with a long dead time has a state per
    sample of delay (157 on the grasp's angle loop), which this costs only as matrix products. An input with
    many changes falls back to ``forced_response``.
    """
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    u = np.asarray(u, float).ravel()
    n, nx = u.size, A.shape[0]
    change = np.flatnonzero(np.diff(u)) + 1
    if change.size > 50 or nx == 0:
        import control
        with np.errstate(all="ignore"):
            return np.atleast_2d(np.asarray(control.forced_response(sys, T=np.arange(n) * sys.dt, U=u).outputs))
    X = np.empty((n, nx))
    x = np.zeros(nx)
    bounds = np.concatenate([[0], change, [n]])
    with np.errstate(all="ignore"):
        for s, e in zip(bounds[:-1], bounds[1:]):
            M = np.zeros((nx + 1, nx + 1))
            M[:nx, :nx] = A
            M[:nx, nx] = B[:, 0] * u[s]
            M[nx, nx] = 1.0
            m = int(min(e - s, 256))
            Z = np.empty((m, nx + 1))                      # z_s ... z_{s+m-1}
            Z[0, :nx], Z[0, nx] = x, 1.0
            for i in range(1, m):
                Z[i] = M @ Z[i - 1]
            Mm_T = np.linalg.matrix_power(M, m).T if e - s > m else None
            for k in range(s, e, m):
                j = min(m, e - k)
                X[k:k + j] = Z[:j, :nx]
                if k + m < e:
                    Z = Z @ Mm_T                           # the next block: z_{k+m+i} = M^m z_{k+i}
            x = (M @ Z[j - 1])[:nx]                        # the state at e
        return C @ X.T + D[:, :1] * u

