"""The controller of :mod:`hil.dobc` written plainly, to check the generated tick against.

:class:`hil.dobc.DobcController` runs generated, unrolled scalar code (three times cheaper
than loops over small lists); this is the same algorithm as its module docstring states it,
with loops over the steps and numpy vectors and matrices, no code generation. It is slow and
is not used to run anything: ``tests/test_dobc.py`` drives both with the same inputs and
requires the same inputs and states to 1e-12, on four structures (diagonal and dense ``g``,
observers and integrators at every step or some).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ReferenceDobc"]


class ReferenceDobc:
    """The algorithm of the ``hil.dobc`` module docstring, written plainly: loops over steps,
    numpy vectors and matrices, no code generation.

    Per tick: z_1 = xd - y_1, z_i = vf_{i-1} - y_i, zbar_i = z_i - eps_i;
    v_i = g_i^-1 (r_i' - f_i - dhat_i + A_i z_i + Lambda_i xi_i + g_{i-1}^T zbar_{i-1}) with
    r_1' = xd_dot and r_i' = (1 - a_f)(v_{i-1} - vf_{i-1}) / Ts; u = sat(v_N); then
    vf_i += (1 - a_f)(v_i - vf_i); eps by the exact first-order step of
    eps_i' = -A_i eps_i + g_i w_i (w_i = v_i - vf_i + eps_{i+1}, or v_N - u for the last
    step with saturation compensation, eps_N = 0 without); xi_i' = zbar_i (Euler);
    observer dhat = delta + c y, delta <- a delta - (1 - a)(c y + f + g w_obs) with
    w_obs = u_applied (last step), v_i ("virtual") or y_{i+1}(x) ("realised");
    delta_0 = -c y_0; filters start at their first command.
    """

    def __init__(self, steps, gamma, Ts, u_min, u_max, observer_input="realised",
                 saturation_compensation=True):
        self.steps, self.gamma, self.Ts = steps, gamma, Ts
        self.u_min, self.u_max = np.array(u_min, float), np.array(u_max, float)
        self.virtual = observer_input == "virtual"
        self.satcomp = saturation_compensation
        self.N = len(steps)
        self.started = False
        self.vf = [None] * (self.N - 1)
        self.eps = [np.zeros(s.n) for s in steps]
        self.xi = [np.zeros(s.n) for s in steps]
        self.delta = [np.zeros(s.n) for s in steps]

    def coord(self, i, x):
        s = self.steps[i]
        return np.array(s.y(x) if s.y is not None else x[s.offset:s.offset + s.n], float)

    def gmat(self, i, t, x, u):
        s = self.steps[i]
        g = s.g(t, x, u, None)
        return np.diag(np.array(g, float)) if s.diagonal_g else np.array(g, float)

    def tick(self, t, x, xd, xd_dot, u_applied):
        N, Ts = self.N, self.Ts
        af = math.exp(-self.gamma * Ts)
        y = [self.coord(i, x) for i in range(N)]
        f = [np.array(s.f(t, x, u_applied, None), float) for s in self.steps]
        g = [self.gmat(i, t, x, u_applied) for i in range(N)]
        obs_a = [np.exp(-np.array(s.mus()) * Ts) if s.mus() is not None else None
                 for s in self.steps]
        obs_c = [(1 - a) / Ts if a is not None else None for a in obs_a]
        if not self.started:
            for i in range(N):
                if obs_a[i] is not None:
                    self.delta[i] = -obs_c[i] * y[i]
        z, zbar, v, dhat = [], [], [], []
        for i, s in enumerate(self.steps):
            if i == 0:
                r, r_dot = np.array(xd, float), np.array(xd_dot, float)
            else:
                if not self.started:
                    self.vf[i - 1] = v[i - 1].copy()
                r = self.vf[i - 1]
                r_dot = (1 - af) * (v[i - 1] - self.vf[i - 1]) / Ts
            z.append(r - y[i])
            zbar.append(z[i] - self.eps[i])
            dhat.append(self.delta[i] + obs_c[i] * y[i] if obs_a[i] is not None else np.zeros(s.n))
            rhs = r_dot - f[i] - dhat[i] + np.array(s.A) * z[i]
            if s.Lambda is not None:
                rhs = rhs + np.array(s.Lambda) * self.xi[i]
            if i > 0:
                rhs = rhs + g[i - 1].T @ zbar[i - 1]
            v.append(np.linalg.solve(g[i], rhs))
        u = np.clip(v[-1], self.u_min, self.u_max)
        new_eps = []
        for i, s in enumerate(self.steps):
            A = np.array(s.A)
            if i < N - 1:
                w = v[i] - self.vf[i] + self.eps[i + 1]
            elif self.satcomp:
                w = v[i] - u
            else:
                w = None
            if w is None:
                new_eps.append(np.zeros(s.n))
            else:
                new_eps.append(np.exp(-A * Ts) * self.eps[i]
                               + (1 - np.exp(-A * Ts)) / A * (g[i] @ w))
            if s.Lambda is not None:
                self.xi[i] = self.xi[i] + Ts * zbar[i]
            if obs_a[i] is not None:
                if i == N - 1:
                    w_obs = np.array(u_applied, float)
                elif self.virtual:
                    w_obs = v[i]
                else:
                    w_obs = y[i + 1]
                a, c = obs_a[i], obs_c[i]
                self.delta[i] = a * self.delta[i] - (1 - a) * (c * y[i] + f[i] + g[i] @ w_obs)
        for i in range(N - 1):
            self.vf[i] = self.vf[i] + (1 - af) * (v[i] - self.vf[i])
        self.eps = new_eps
        self.started = True
        return u, {"z": z, "zbar": zbar, "v": v, "dhat": dhat}
