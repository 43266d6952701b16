"""Closed-loop modes of a scenario at its final operating point: the linearised sampled loop.

One tick of ``hil simulate``'s loop (the true plant's RK4 step with the scenario's loss of
effectiveness, the state estimator fed the unquantised angles and tacho speeds, the
controller, the one-tick command delay) is a map ``z_{k+1} = Phi(z_k)`` of 40 states; this
runs it to the equilibrium from the scenario's initial state, differentiates it by central
differences and prints the least-damped oscillatory mode of each axis as ``s = ln(z) / Ts``.
The estimator's dead band is set to 0 (it is not differentiable); with ``sensors.ideal`` the
estimator's states are dropped. Used for docs/controller.md, "Robustness: the tail-map case".

    PYTHONPATH=. python benchmarks/loop_modes.py configs/paper_sim1.yaml \
        --set truth.tail.a=0.10 --set truth.tail.b_pos=0.13 --set truth.tail.b_neg=0.13

``--estimator-set KEY=VALUE`` builds the estimator from a config with these extra keys (e.g.
``plant.tail.a=0.10``: an estimator that predicts with the true tail map while the controller
keeps the model).
"""

from __future__ import annotations

import argparse

import numpy as np

from hil import build
from hil.plant import Disturbance, make_rhs, rk4_step


def loop_map(cfgfile: str, sets: list[str], est_sets: list[str], loe: float = 0.85):
    """``(tick, z0, Ts, ideal)``: the one-tick map of the whole loop and its first state."""
    extra = ["estimator.deadband_counts=0"]
    cfg = build.load_config(cfgfile, sets + extra)
    rhs = make_rhs(build.truth_params(cfg))
    tp = build.truth_params(cfg)
    ctl = build.controller(cfg)
    est = build.estimator(build.load_config(cfgfile, sets + extra + est_sets)
                          if est_sets else cfg)
    ideal, Ts, sub = cfg["sensors.ideal"], cfg.sample_time_s, cfg["plant.rk4_substeps"]
    kt, km = tp.tail.speed_gain, tp.main.speed_gain
    dist = Disturbance(effectiveness_main=loe)

    def pack(px, es, cs, mv):
        return np.array(list(px) + es.x + es.d + es.u_prev + cs.vf[0] + cs.vf[1] + cs.eps[0]
                        + cs.eps[1] + cs.eps[2] + cs.xi[1] + cs.delta[1] + list(mv) + es.theta
                        + es.filt[0] + es.filt[1])

    def tick(z):
        z = [float(v) for v in z]
        es = est.initial_state()
        es.started, es.x, es.d, es.u_prev = True, z[6:12], z[12:14], z[14:16]
        es.theta, es.filt = z[32:34], [z[34:37], z[37:40]]
        cs = ctl.initial_state()
        cs.started = True
        cs.vf, cs.eps = [z[16:18], z[18:20]], [z[20:22], z[22:24], z[24:26]]
        cs.xi, cs.delta = [[0.0, 0.0], z[26:28], [0.0, 0.0]], [[0.0, 0.0], z[28:30], [0.0, 0.0]]
        px, mv = tuple(z[0:6]), (z[30], z[31])
        xh = list(px) if ideal else est.update(es, px[0], px[1], kt * px[4], km * px[5], mv)
        u = ctl.step(cs, 0.0, xh, (0.0, 0.0), (0.0, 0.0), mv)
        return pack(rk4_step(px, mv[0], mv[1], Ts, rhs, dist, sub), es, cs, u)

    px = tuple(build.initial_state(cfg))
    es, cs = est.initial_state(), ctl.initial_state()
    xh = list(px) if ideal else est.update(es, px[0], px[1], kt * px[4], km * px[5], (0.0, 0.0))
    u = ctl.step(cs, 0.0, xh, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    return tick, pack(rk4_step(px, 0.0, 0.0, Ts, rhs, dist, sub), es, cs, u), Ts, ideal


def modes(cfgfile: str, sets: list[str], est_sets: list[str] = (), seconds: float = 150.0):
    """``(equilibrium, residual, [(s, zeta, axis), ...])`` with ``s`` in rad/s."""
    tick, z, Ts, ideal = loop_map(cfgfile, list(sets), list(est_sets))
    for _ in range(int(round(seconds / Ts))):
        z = tick(z)
    f0 = tick(z)
    n = len(z)
    J = np.empty((n, n))
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = 1e-7 * max(1.0, abs(z[i]))
        J[:, i] = (tick(z + dz) - tick(z - dz)) / (2 * dz[i])
    keep = [i for i in range(n) if not (ideal and (6 <= i < 16 or i >= 32))]  # no estimator
    lam, V = np.linalg.eig(J[np.ix_(keep, keep)])
    out = []
    with np.errstate(divide="ignore", invalid="ignore"):
        s_all = np.log(lam.astype(complex)) / Ts
    for i in np.argsort(-s_all.real):
        s = s_all[i]
        if not np.isfinite(s) or s.imag < -1e-9:
            continue
        wn = abs(s)
        yaw = abs(V[0, i]) + abs(V[2, i]) / max(wn, 1e-9)
        pitch = abs(V[1, i]) + abs(V[3, i]) / max(wn, 1e-9)
        out.append((s, -s.real / wn if wn else 1.0, "yaw" if yaw > pitch else "pitch"))
    return z, float(np.abs(f0 - z).max()), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--estimator-set", action="append", default=[])
    ap.add_argument("--seconds", type=float, default=150.0)
    a = ap.parse_args()
    z, res, out = modes(a.config, a.set, a.estimator_set, a.seconds)
    print(f"operating point: u_tail {z[4]:.3f} V, u_main {z[5]:.3f} V (residual {res:.1e})")
    for axis in ("yaw", "pitch"):
        osc = [(s, zeta) for s, zeta, ax in out if ax == axis and abs(s.imag) > 1e-6
               and abs(s) < 30]
        s, zeta = min(osc, key=lambda q: q[1])
        print(f"{axis}: least-damped mode {s.real:.3f} {s.imag:+.3f}j rad/s, zeta {zeta:.3f}")


if __name__ == "__main__":
    main()
