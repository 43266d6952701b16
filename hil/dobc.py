"""Disturbance-observer-based integral backstepping with command-filtered compensation.

The general design of paper §3 for square affine strict-feedback systems with any number of
state groups (the paper writes three; nothing in it depends on that). Each step ``i`` controls
a coordinate ``y_i`` of the full state with the model

    y_i' = f_i(t, x, u, params) + g_i(t, x, u, params) y_{i+1} + d_i,     y_{N+1} = u,

where ``y_i = h_i(x)`` (default: a slice of ``x``). Letting ``y_i`` be a function of ``x``
rather than a slice is what lets the TRMS use the rotor thrust ``rho_1(x_3)`` as the virtual
input of step 2 (paper eq. 72–75, 80): its step 3 is ``rho_1' = J1 f_2 + J1 g_2 u``.

Per step (``z_1 = x_d - y_1``, ``z_i = v_{i-1,f} - y_i``, ``zbar_i = z_i - eps_i``):

    v_i    = g_i^-1 ( r_i' - f_i - dhat_i + A_i z_i + Lambda_i xi_i + g_{i-1}^T zbar_{i-1} )
    vf_i'  = gamma (v_i - vf_i)                                 (i < N; u = sat(v_N))
    eps_i' = -A_i eps_i + g_i (v_i - vf_i + eps_{i+1})          (i < N)
    eps_N' = -A_N eps_N + g_N (v_N - sat(v_N))                   (saturation compensation)
    xi_i'  = zbar_i                                             (integral of the compensated error)
    dhat_i = delta_i + mu_i y_i,   delta_i' = -mu_i delta_i - mu_i^2 y_i - mu_i (f_i + g_i w_i)

Corrections to the printed equations, each also noted where it is used below:

- eq. 77 prints ``v_1 = x_d' - A_1 z_1``; with ``z_1 = x_d - x_1`` the stabilising sign is
  ``+ A_1 z_1`` (then ``z_1' = -A_1 z_1 + z_2 + ...``). The general form (eq. 11) has ``+``.
- eqs. 25, 39, 82 print ``-A_i chi_i`` in the eps dynamics, and eq. 19 prints ``-A_1 xi_1``;
  the derivation (eq. 23) needs ``Lambda_i``. Here the integrator integrates ``zbar_i``
  directly (``xi_i`` is the paper's ``xi_i - chi_i``), which gives the same compensated-error
  dynamics ``zbar_i' = -A_i zbar_i - Lambda_i xibar_i + ...`` with one state fewer, and does not
  wind up when the input saturates.
- eq. 78 feeds the observer the virtual control ``v_2``; the plant receives the realised
  ``rho_1(x_3)``. Default ``observer_input="realised"`` feeds ``y_{i+1}(x)`` (the textbook error
  dynamics ``e' = -mu e - d'``); ``"virtual"`` keeps the paper's form.
- Saturation (not in the paper): ``eps_N`` absorbs ``v_N - sat(v_N)`` (Farrell-style command
  filtered compensation), and the last step's observer sees the *applied* input.

Discretisation is exact for a zero-order-held sample period ``Ts``: ``vf += (1 - a)(v - vf)``
with ``a = exp(-gamma Ts)`` and the derivative ``(1 - a)(v - vf)/Ts`` (consistent with the
update), ``eps`` by the exact first-order step, and the observer in the form
``dhat_k = delta_k + c y_k``, ``delta_{k+1} = a delta_k - (1 - a)(c y_k + f_k + g_k w_k)``,
``a = exp(-mu Ts)``, ``c = (1 - a)/Ts`` (control_notes.md §2), initialised so ``dhat_0 = 0``.
Order within a tick: read x_k, dhat_k, errors, virtual controls, ``u = sat(v_N)``, then advance
filters, eps, integrators and observers.

The controller object is immutable configuration; all that changes lives in a
``DobcState`` record (``copy()`` gives an independent one), so replay and tests are trivial.
"""

from __future__ import annotations

import itertools
import linecache
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Step", "DobcState", "DobcController", "gain_problems"]

Vec = Sequence[float]
ModelFn = Callable[[float, Vec, Vec, object], Vec]


def _default_slice(lo: int, hi: int) -> Callable[[Vec], list[float]]:
    def y(x: Vec) -> list[float]:
        return list(x[lo:hi])

    return y


@dataclass(frozen=True)
class Step:
    """One backstepping step.

    Parameters
    ----------
    n : int
        Dimension of this step's coordinate ``y_i`` (and of ``y_{i+1}``: the system is square).
    f, g : callable ``(t, x, u, params)``
        Nominal drift and input matrix of ``y_i' = f + g y_{i+1}``. With ``diagonal_g`` (the
        default) ``g`` returns the ``n`` diagonal entries; otherwise an ``n x n`` nested
        sequence. Must be invertible along trajectories (Assumption 2).
    A : sequence of float
        Diagonal of ``A_i`` (> 0).
    Lambda : sequence of float or None
        Diagonal of ``Lambda_i`` (> 0), or ``None`` for no integrator in this step.
    mu : float, sequence of float or None
        Observer gain (1/s), one for every channel or one per channel (``n`` values), or
        ``None`` for no disturbance observer in this step.
    y : callable ``(x) -> sequence`` or None
        The coordinate of this step; ``None`` means ``x[offset:offset + n]``.
    offset : int
        Slice start when ``y`` is None.
    diagonal_g : bool
        Whether ``g`` returns only its diagonal.
    """

    n: int
    f: ModelFn
    g: ModelFn
    A: tuple[float, ...]
    Lambda: tuple[float, ...] | None = None
    mu: float | tuple[float, ...] | None = None
    y: Callable[[Vec], Vec] | None = None
    offset: int = 0
    diagonal_g: bool = True

    def coordinate(self) -> Callable[[Vec], Vec]:
        return self.y if self.y is not None else _default_slice(self.offset, self.offset + self.n)

    def mus(self) -> tuple[float, ...] | None:
        """The observer gain of each channel (``n`` values), or ``None`` without observer."""
        if self.mu is None or (isinstance(self.mu, int | float) and not self.mu):
            return None  # None or 0: no observer, as before gains per channel
        if isinstance(self.mu, int | float):
            return (float(self.mu),) * self.n
        return tuple(float(m) for m in self.mu)


def gain_problems(steps: Sequence[Step], gamma: float) -> list[tuple[str, str]]:
    """Check the gain conditions of §3.4; returns ``(gain name, what is wrong)`` pairs.

    Each ``J_i = [[0, I], [-Lambda_i, -A_i]]`` (or ``-A_i`` without integrator) must be
    Hurwitz; observer gains and ``gamma`` must be positive.
    """
    problems = []
    if not gamma > 0:
        problems.append(("gamma", f"must be > 0, got {gamma}"))
    for i, s in enumerate(steps, start=1):
        if len(s.A) != s.n:
            problems.append((f"A{i}", f"needs {s.n} values, got {len(s.A)}"))
            continue
        if s.Lambda is not None and len(s.Lambda) != s.n:
            problems.append((f"Lambda{i}", f"needs {s.n} values, got {len(s.Lambda)}"))
            continue
        if s.Lambda is None:
            J = -np.diag(s.A)
        else:
            J = np.block([[np.zeros((s.n, s.n)), np.eye(s.n)],
                          [-np.diag(s.Lambda), -np.diag(s.A)]])
        eig = np.linalg.eigvals(J)
        if not np.all(np.real(eig) < 0):
            name = f"A{i}" if s.Lambda is None else f"A{i}/Lambda{i}"
            problems.append((name, f"J{i} is not Hurwitz (eigenvalues "
                                   f"{', '.join(f'{e:.3g}' for e in eig)}); §3.4 needs every "
                                   "eigenvalue in the open left half-plane, i.e. A, Lambda > 0"))
        if s.mu is not None:
            mus = s.mus()
            if len(mus) != s.n:
                problems.append((f"mu{i}", f"needs 1 or {s.n} values, got {len(mus)}"))
            elif not all(m > 0 for m in mus):
                problems.append((f"mu{i}", f"must be > 0, got {s.mu}"))
    return problems


_GENERATED = itertools.count(1)
"""Numbers the generated tick sources (their file names in tracebacks)."""
_ARGS = ("t", "x", "xd", "xd_dot", "u_applied")
_FROM_STATE = frozenset(("st", "eps", "xi", "delta", "vf"))
"""Names the update binds from the state itself, not from the hand-over."""
_ASSIGN = re.compile(r"^\s+([A-Za-z_][\w, ]*?),? = ")
_NAME = re.compile(r"\b[A-Za-z_]\w*\b")


@dataclass
class DobcState:
    """Everything that changes in the controller: filters, compensators, integrators,
    observers, and the last tick's outputs (for recording). One list per step."""

    vf: list[list[float]]
    eps: list[list[float]]
    xi: list[list[float]]
    delta: list[list[float]]
    started: bool = False
    # Outputs of the last step() call (read by the recorder, never by the controller).
    z: list[list[float]] = field(default_factory=list)
    zbar: list[list[float]] = field(default_factory=list)
    v: list[list[float]] = field(default_factory=list)
    dhat: list[list[float]] = field(default_factory=list)
    u_requested: list[float] = field(default_factory=list)
    pending: tuple | None = None
    """Between :meth:`DobcController.output` and :meth:`DobcController.update`: the tick's
    intermediate values the update needs (``None`` when no tick is half done)."""

    def copy(self) -> DobcState:
        c = [[list(a) for a in getattr(self, k)] for k in ("vf", "eps", "xi", "delta", "z",
                                                          "zbar", "v", "dhat")]
        return DobcState(c[0], c[1], c[2], c[3], self.started, c[4], c[5], c[6], c[7],
                         list(self.u_requested), self.pending)


def _solve(M: Vec, b: list[float]) -> list[float]:
    """Solve the small dense system ``M x = b`` (Gaussian elimination, partial pivoting)."""
    n = len(b)
    a = [list(map(float, row)) + [b[i]] for i, row in enumerate(M)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(a[r][c]))
        a[c], a[p] = a[p], a[c]
        piv = a[c][c]
        if piv == 0.0:
            raise ZeroDivisionError("g is singular (Assumption 2 violated)")
        for r in range(c + 1, n):
            k = a[r][c] / piv
            if k:
                for j in range(c, n + 1):
                    a[r][j] -= k * a[c][j]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        x[r] = (a[r][n] - sum(a[r][j] * x[j] for j in range(r + 1, n))) / a[r][r]
    return x


class DobcController:
    """The §3 controller for the given steps.

    Parameters
    ----------
    steps : sequence of Step
        From the output step (1) to the input step (N).
    gamma : float
        Command-filter cut-off (rad/s), common to all filters as in the paper.
    sample_time_s : float
        Tick period ``Ts`` (s); the discretisation is exact for this period.
    u_min, u_max : sequence of float
        Input saturation per channel (the last step's units, V for the TRMS).
    params : object
        Passed to every ``f``/``g`` as ``params``.
    observer_input : {"realised", "virtual"}
        What the step-``i`` observer takes as the step's input (see the module docstring).
    saturation_compensation : bool
        Let ``eps_N`` absorb the saturation deficit (anti-windup); ``False`` drops ``eps_N``.
    """

    def __init__(self, steps: Sequence[Step], gamma: float, sample_time_s: float,
                 u_min: Vec, u_max: Vec, params: object = None,
                 observer_input: str = "realised", saturation_compensation: bool = True):
        if observer_input not in ("realised", "virtual"):
            raise ValueError("observer_input must be 'realised' or 'virtual', "
                             f"got {observer_input!r}")
        for s, nxt in zip(steps, steps[1:]):
            if s.n != nxt.n:
                raise ValueError("the system must be square: every step has the same dimension")
        self.steps = tuple(steps)
        self.N = len(steps)
        self.gamma = gamma
        self.Ts = sample_time_s
        self.u_min, self.u_max = list(u_min), list(u_max)
        self.params = params
        self.virtual_observer = observer_input == "virtual"
        self.observer_input = observer_input
        self.saturation_compensation = saturation_compensation
        self._y = [s.coordinate() for s in self.steps]
        Ts = sample_time_s
        self._af = math.exp(-gamma * Ts)
        self._kf = (1.0 - self._af) / Ts  # filter derivative consistent with its update
        # Exact first-order step for eps: eps <- ae eps + be w.
        self._ae = [[math.exp(-a * Ts) for a in s.A] for s in self.steps]
        self._be = [[(1.0 - math.exp(-a * Ts)) / a for a in s.A] for s in self.steps]
        # Observer constants per step and channel (0.0 where the step has no observer).
        self._ao = [[math.exp(-m * Ts) for m in s.mus()] if s.mus() is not None else [0.0] * s.n
                    for s in self.steps]
        self._co = [[(1.0 - ao) / Ts for ao in aos] for aos in self._ao]
        self.source = self._generate()
        namespace = {
            "Y": tuple(self._y), "Fn": tuple(s.f for s in self.steps),
            "G": tuple(s.g for s in self.steps), "P": params, "KF": self._kf,
            "_solve": _solve, "_start": self._start,
        }
        # Registered like the methods dataclasses and attrs generate: a traceback shows the
        # line, and inspect.getsource finds it.
        filename = f"<hil.dobc tick: {self.N} steps, #{next(_GENERATED)}>"
        linecache.cache[filename] = (len(self.source), None,
                                     self.source.splitlines(keepends=True), filename)
        exec(compile(self.source, filename, "exec"), namespace)
        self._step = namespace["_step"]
        self._output = namespace["_output"]
        self._update = namespace["_update"]

    def initial_state(self) -> DobcState:
        """A fresh state: filters start at their first command, eps = xi = 0, dhat_0 = 0."""
        z = [[0.0] * s.n for s in self.steps]
        return DobcState(
            vf=[list(r) for r in z[:-1]], eps=[list(r) for r in z], xi=[list(r) for r in z],
            delta=[list(r) for r in z], z=[list(r) for r in z], zbar=[list(r) for r in z],
            v=[list(r) for r in z], dhat=[list(r) for r in z], u_requested=list(z[-1]),
        )

    def step(self, st: DobcState, t: float, x: Vec, xd: Vec, xd_dot: Vec,
             u_applied: Vec) -> list[float]:
        """One control tick; returns the saturated input ``u_k`` and updates ``st`` in place:
        :meth:`output` and :meth:`update` in one (the same lines, without the hand-over).

        Parameters
        ----------
        st : DobcState
            The controller's state; advanced to the next tick.
        t : float
            Time of this sample (s), from the caller's clock.
        x : sequence of float
            The (estimated) full state at ``t``.
        xd, xd_dot : sequence of float
            The reference for ``y_1`` and its time derivative.
        u_applied : sequence of float
            The input actually applied to the plant over the coming sample period (after
            saturation and any transport delay); feeds the last step's observer and the
            ``u`` argument of ``f``/``g``.
        """
        if st.pending is not None:
            self._update(st)
        return self._step(st, t, x, xd, xd_dot, u_applied)

    def output(self, st: DobcState, t: float, x: Vec, xd: Vec, xd_dot: Vec,
               u_applied: Vec) -> list[float]:
        """This tick's input ``u_k`` (arguments as :meth:`step`), without the state advance:
        a loop sends it first and calls :meth:`update` while the device works, as Drake
        separates a system's outputs from its updates.

        ``st.z``, ``zbar``, ``v``, ``dhat`` and ``u_requested`` are this tick's on return,
        and ``st.pending`` holds what the update needs; ``eps``, ``xi``, ``vf`` and the
        observers advance at :meth:`update`, which the next ``output`` or ``step`` runs if
        nobody did. The arithmetic is :meth:`step`'s, to the bit.
        """
        if st.pending is not None:
            self._update(st)
        return self._output(st, t, x, xd, xd_dot, u_applied)

    def update(self, st: DobcState) -> None:
        """Advance ``st`` past the tick :meth:`output` computed (nothing if none is pending)."""
        if st.pending is not None:
            self._update(st)

    def _start(self, st: DobcState, x: Vec) -> None:
        for i, s in enumerate(self.steps):
            if s.mus() is not None:  # delta_0 = -c y_0 so that dhat_0 = 0 (no phantom disturbance)
                c = self._co[i]
                st.delta[i] = [-cj * yj for cj, yj in zip(c, self._y[i](x))]

    def _generate(self) -> str:
        """Source of the tick function, unrolled over steps and channels.

        The algorithm is the one in the module docstring; unrolling it into scalar Python for
        the given structure (which steps have integrators and observers, which ``g`` are
        diagonal) makes a tick about three times cheaper than looping over small lists, which
        is what keeps the TRMS controller inside its per-tick budget.
        """
        N, last = self.N, self.N - 1
        L: list[str] = ["def _step(st, t, x, xd, xd_dot, u_applied):",
                        "    if not st.started:", "        _start(st, x)",
                        "    eps = st.eps; xi = st.xi; delta = st.delta; vf = st.vf"]
        for i in range(N):
            L += [f"    y{i} = Y[{i}](x)", f"    f{i} = Fn[{i}](t, x, u_applied, P)",
                  f"    g{i} = G[{i}](t, x, u_applied, P)"]

        def g_entry(i: int, j: int, k: int) -> str:
            return (f"g{i}[{j}]" if j == k else "0.0") if self.steps[i].diagonal_g else \
                f"g{i}[{j}][{k}]"

        for i, s in enumerate(self.steps):
            n = s.n
            ch = range(n)
            for j in ch:
                r = f"xd[{j}]" if i == 0 else f"vf{i - 1}_{j}"
                rd = f"xd_dot[{j}]" if i == 0 else f"KF * (v{i - 1}_{j} - vf{i - 1}_{j})"
                L.append(f"    z{i}_{j} = {r} - y{i}[{j}]")
                L.append(f"    zb{i}_{j} = z{i}_{j} - eps[{i}][{j}]")
                terms = [rd, f"- f{i}[{j}]", f"+ {s.A[j]!r} * z{i}_{j}"]
                if s.mus() is not None:
                    L.append(f"    dh{i}_{j} = delta[{i}][{j}] + {self._co[i][j]!r} * y{i}[{j}]")
                    terms.append(f"- dh{i}_{j}")
                if s.Lambda is not None:
                    terms.append(f"+ {s.Lambda[j]!r} * xi[{i}][{j}]")
                if i > 0:  # + g_{i-1}^T zbar_{i-1}
                    terms += [f"+ {g_entry(i - 1, k, j)} * zb{i - 1}_{k}" for k in range(n)
                              if g_entry(i - 1, k, j) != "0.0"]
                L.append(f"    rhs{i}_{j} = " + " ".join(terms))
            vs = ", ".join(f"v{i}_{j}" for j in ch)
            if s.diagonal_g:
                for j in ch:
                    L.append(f"    v{i}_{j} = rhs{i}_{j} / g{i}[{j}]")
            else:
                L.append(f"    {vs}, = _solve(g{i}, [{', '.join(f'rhs{i}_{j}' for j in ch)}])")
            if i < last:
                L.append("    if not st.started:")
                L.append(f"        vf[{i}] = [{vs}]")
                L.append(f"    {', '.join(f'vf{i}_{j}' for j in ch)}, = vf[{i}]")
            L.append(f"    st.z[{i}] = [{', '.join(f'z{i}_{j}' for j in ch)}]")
            L.append(f"    st.zbar[{i}] = [{', '.join(f'zb{i}_{j}' for j in ch)}]")
            L.append(f"    st.v[{i}] = [{vs}]")
            L.append(f"    st.dhat[{i}] = " + (f"[{', '.join(f'dh{i}_{j}' for j in ch)}]"
                                              if s.mus() is not None
                                              else f"[{', '.join(['0.0'] * n)}]"))
        n = self.steps[last].n
        for j in range(n):
            L.append(f"    u{j} = v{last}_{j}")
            L.append(f"    u{j} = {self.u_min[j]!r} if u{j} < {self.u_min[j]!r} else "
                     f"({self.u_max[j]!r} if u{j} > {self.u_max[j]!r} else u{j})")
        L.append(f"    st.u_requested = st.v[{last}]")
        n_out = len(L)  # the output ends here; the advance follows

        # Advance compensators, integrators, filters and observers.
        Ts, bf = self.Ts, 1.0 - self._af
        for i, s in enumerate(self.steps):
            n = s.n
            ch = range(n)
            if i < last:
                w = [f"(v{i}_{j} - vf{i}_{j} + eps[{i + 1}][{j}])" for j in ch]
            elif self.saturation_compensation:
                w = [f"(v{i}_{j} - u{j})" for j in ch]
            else:
                w = None
            if w is None:
                L.append(f"    ne{i} = [{', '.join(['0.0'] * n)}]")
            else:
                gw = [" + ".join(f"{g_entry(i, j, k)} * {w[k]}" for k in ch
                                 if g_entry(i, j, k) != "0.0") for j in ch]
                L.append(f"    ne{i} = [" + ", ".join(
                    f"{self._ae[i][j]!r} * eps[{i}][{j}] + {self._be[i][j]!r} * ({gw[j]})"
                    for j in ch) + "]")
            if s.Lambda is not None:
                L.append(f"    xi[{i}] = [" + ", ".join(
                    f"xi[{i}][{j}] + {Ts!r} * zb{i}_{j}" for j in ch) + "]")
            if i < last:
                L.append(f"    vf[{i}] = [" + ", ".join(
                    f"vf{i}_{j} + {bf!r} * (v{i}_{j} - vf{i}_{j})" for j in ch) + "]")
            if s.mus() is not None:
                if i == last:
                    w_in = [f"u_applied[{k}]" for k in ch]
                elif self.virtual_observer:
                    w_in = [f"v{i}_{k}" for k in ch]
                else:
                    L.append(f"    w{i} = y{i + 1}")
                    w_in = [f"w{i}[{k}]" for k in ch]
                a, c = self._ao[i], self._co[i]
                L.append(f"    delta[{i}] = [" + ", ".join(
                    f"{a[j]!r} * delta[{i}][{j}] - {1.0 - a[j]!r} * ({c[j]!r} * y{i}[{j}] + "
                    f"f{i}[{j}] + "
                    + " + ".join(f"{g_entry(i, j, k)} * {w_in[k]}" for k in ch
                                 if g_entry(i, j, k) != "0.0") + ")" for j in ch) + "]")
        L.append(f"    st.eps = [{', '.join(f'ne{i}' for i in range(N))}]")
        L.append("    st.started = True")
        ret = f"    return [{', '.join(f'u{j}' for j in range(n))}]"
        out_lines, adv_lines = L[1:n_out], L[n_out:]
        # What the advance reads of the output's locals: handed over in st.pending.
        assigned = set(_ARGS)
        for line in out_lines:
            m = _ASSIGN.match(line)
            if m:
                assigned.update(name.strip() for name in m.group(1).split(",") if name.strip())
        used = set(_NAME.findall("\n".join(adv_lines)))
        handed = sorted((used & assigned) - _FROM_STATE)
        pack = ", ".join(handed) + ","
        step = [L[0], *out_lines, *adv_lines, ret]
        output = ["def _output" + L[0][len("def _step"):], *out_lines,
                  f"    st.pending = ({pack})", ret]
        update = ["def _update(st):", f"    {pack} = st.pending",
                  "    eps = st.eps; xi = st.xi; delta = st.delta; vf = st.vf", *adv_lines,
                  "    st.pending = None"]
        return "\n\n\n".join("\n".join(f) for f in (step, output, update)) + "\n"
