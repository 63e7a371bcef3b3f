"""Passivity of the varying impedance: the energy audit, the energy tank, and a stability test.

In the world frame the impedance (eqs 4-5) is C e' + K_w e = F with K_w = R^T diag(k_t, k_n) R
and C = tau K_w (eq. 11), e the deviation from the target. With the storage V = e^T K_w e / 2,

    F . e' = e'^T C e' + dV/dt - (1/2) e^T K_w' e,

so the patient's work goes into the damper (e'^T C e' >= 0, dissipated) and the spring, and
the controller itself generates the power P = (1/2) e^T K_w' e that nobody supplied. With
R' = theta' J R (J = [[0, 1], [-1, 0]]) and xi = R e,

    P = 1/2 k_t' xi_t^2 + 1/2 k_n' xi_n^2 + theta' (k_t - k_n) xi_t xi_n

(:func:`generated_power`): a rising stiffness injects energy (2 J for 200 -> 1800 N/m at 5 cm),
a falling one removes it, and a *turning* frame with k_t != k_n moves energy between the axes
in either direction. On the progress reference k' and theta' are the schedule's rates in phase
times the phase rate s', so the hand's speed sets them.

Discrete audit, per tick i (xi_prev = R_i e_{i-1}, the previous state in this tick's frame;
E(K, xi) = xi^T K xi the doubled spring energy):

* injected by the stiffness change K_{i-1} -> K_i:
      I_i = 1/2 (E(K_i, xi_prev) - E(K_{i-1}, xi_prev))
* the frame's rotation R_{i-1} -> R_i:
      Rot_i = 1/2 (E(K_{i-1}, R_i e_{i-1}) - E(K_{i-1}, R_{i-1} e_{i-1}))
* dissipated by the dampers C_i = tau K_i:
      D_i = E(K_i, xi_i - xi_prev) / T

I_i + Rot_i = 1/2 e_{i-1}^T (K_w,i - K_w,i-1) e_{i-1} exactly: everything the spring gains that
the patient did not supply. The net energy the controller generated is sum (I + Rot) - sum D
(passive when <= 0 over every prefix). D_i underestimates the damper's exact dissipation over
the tick (Cauchy-Schwarz), so the net is an upper bound.

The energy tank (Ferraguti, Secchi, Fantuzzi, "A tank-based approach to impedance control with
variable stiffness", ICRA 2013): a store T in [T_min, T_max] J filled by what the dampers
dissipate and drawn on by every change of the world-frame stiffness that costs energy at the
current deviation, rotation included (:class:`TankTNVIC`). Starting at T_0 = T_min, the
tank's level is T_min + sum (D - I - Rot) - what overflowed T_max, so sum (I + Rot) - sum D
<= 0 over every prefix of every run: the controller never generates net energy (up to
rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.control.safety import SafetyLimits
from rlfd_cli.control.tnvic import TNVIC, ControlTable
from rlfd_cli.tickmath import ScalarOps

FloatArray = NDArray[np.float64]

#: Ticks per piece of the audit's per-tick terms: a piece's temporaries of a few hundred
#: runs stay in the cache (the block sums are taken over whole blocks all the same).
AUDIT_PIECE = 128
#: Runs from which the audit's running sums add whole rows (:func:`cumsum_ticks`).
CUMSUM_ROWS_FROM = 64

#: Default tank bounds (J). T_max bounds what the tank can release at once: 0.5 J is the
#: spring energy f_max^2 / (2 k) of a full 10 N push held at k = 100 N/m, the softest
#: stiffness the schedules use; T_min keeps the store strictly positive (Ferraguti 2013).
TANK_MAX_DEFAULT = 0.5
TANK_MIN_DEFAULT = 1e-3


@dataclass(frozen=True)
class TankSettings:
    """Energy tank bounds, J (``enabled`` False: the paper's controller, no tank)."""

    enabled: bool = False
    t_max: float = TANK_MAX_DEFAULT
    t_min: float = TANK_MIN_DEFAULT

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_max) and math.isfinite(self.t_min)
                and 0 < self.t_min < self.t_max):
            raise ValueError(f"tank bounds need 0 < t_min < t_max, got {self.t_min!r}, "
                             f"{self.t_max!r}")

    def as_attrs(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "t_max_j": self.t_max, "t_min_j": self.t_min}


class TankTNVIC(TNVIC):
    """The TNVIC with an energy tank: the table's stiffness (k_t, k_n in the TN frame of the
    tick's index) is a *request*; the stiffness applied is a world-frame matrix
    K_a = [[a11, a12], [a12, a22]] N/m that moves toward the request R^T diag(k_t, k_n) R
    only as far as the tank (``tank``, J) pays for. Same tick interface and ops as
    :class:`TNVIC` (floats or (B,) arrays), and the same references (clock or progress).

    The step toward the request, dK = K_req - K_a, changes the spring's energy at the current
    deviation e by 1/2 e^T dK e: stiffness rises and falls *and the frame's rotation* (a
    turning frame with k_t != k_n changes K_w, module docstring) in one number. A step that
    costs nothing or releases energy is taken whole (the release goes into the tank); a
    costly one is taken as the fraction lambda = min(1, (tank - T_min) / cost): the energy
    is linear in lambda, and K_a + lambda dK, a convex combination of positive definite
    matrices, stays positive definite. ``k_t``, ``k_n``, ``k_tn`` read K_a in the tick's TN
    frame (k_tn = 0 whenever the tank could pay)."""

    def __init__(self, table: ControlTable, limits: SafetyLimits, tank: TankSettings, *,
                 ops: Any = ScalarOps, batch: int | None = None) -> None:
        super().__init__(table, limits, ops=ops, batch=batch)
        c, s = np.cos(table.theta), np.sin(table.theta)
        kt, kn = table.k_t, table.k_n
        gather = isinstance(self._mu1, np.ndarray)

        def col(a: NDArray[np.float64]) -> Any:
            return np.ascontiguousarray(a) if gather else a.tolist()

        # The request in the world frame, R^T diag(k_t, k_n) R, per tick.
        self._r11 = col(c * c * kt + s * s * kn)
        self._r12 = col(c * s * (kt - kn))
        self._r22 = col(s * s * kt + c * c * kn)
        const = ops.const  # the tick's constants as its path's cheapest operands
        self._tau_dt = const(table.tau / table.dt)
        self._t_max = const(tank.t_max)
        self._t_min = const(tank.t_min)
        self._k = tuple(const(v) for v in (0.0, 0.5, 1.0, 2.0))
        zero = 0.0 if batch is None else np.zeros(batch)
        self.a11 = self._r11[0] + zero
        self.a12 = self._r12[0] + zero
        self.a22 = self._r22[0] + zero
        self.tank = tank.t_min + zero
        self._tn_tick = -1  # the tick whose K_a in the TN frame _tn_values holds
        self._tn_values: tuple[Any, Any, Any] = (zero, zero, zero)

    def _tn(self) -> tuple[Any, Any, Any]:
        """K_a in the tick's frame (k_t, k_n, k_tn), computed once per tick (the loop logs
        all three)."""
        if self._tn_tick == self.i:
            return self._tn_values
        j = self.j
        c, s = self._cos[j], self._sin[j]
        a11, a12, a22 = self.a11, self.a12, self.a22
        self._tn_tick = self.i
        self._tn_values = (c * c * a11 + 2 * c * s * a12 + s * s * a22,
                           s * s * a11 - 2 * c * s * a12 + c * c * a22,
                           c * s * (a22 - a11) + (c * c - s * s) * a12)
        return self._tn_values

    @property
    def k_t(self) -> Any:
        """Applied stiffness along the tick's tangent, N/m."""
        return self._tn()[0]

    @property
    def k_n(self) -> Any:
        """Applied stiffness along the tick's normal, N/m."""
        return self._tn()[1]

    @property
    def k_tn(self) -> Any:
        """Applied T-N coupling stiffness in the tick's frame, N/m (0 unless the tank held
        part of a turn back)."""
        return self._tn()[2]

    def step(self, x1: Any, x2: Any, f1: Any, f2: Any) -> tuple[Any, Any, Any, Any]:
        i = self._index(x1, x2)
        ops = self.ops
        e1, e2 = self.e1, self.e2
        d11 = self._r11[i] - self.a11
        d12 = self._r12[i] - self.a12
        d22 = self._r22[i] - self.a22
        zero, half, one, two = self._k
        cost = half * (d11 * e1 * e1 + two * d12 * e1 * e2 + d22 * e2 * e2)  # J, the full step
        allowed = ops.maximum(self.tank - self._t_min, zero)
        free = one * (cost <= zero)  # a step that costs nothing or releases energy: lambda = 1
        lam = (allowed + free) / (ops.maximum(cost, allowed) + free)
        self.a11 = a11 = self.a11 + lam * d11
        self.a12 = a12 = self.a12 + lam * d12
        self.a22 = a22 = self.a22 + lam * d22
        tank = self.tank - lam * cost
        # eqs 4-5 with the applied stiffness, exact for a held force (as TNVIC.step):
        # g = K_a^-1 F, and c = tau K_a keeps one time constant.
        det = a11 * a22 - a12 * a12
        g1 = (a22 * f1 - a12 * f2) / det
        g2 = (a11 * f2 - a12 * f1) / det
        alpha = self._alpha
        self.e1 = n1 = g1 + (e1 - g1) * alpha
        self.e2 = n2 = g2 + (e2 - g2) * alpha
        q1, q2 = n1 - e1, n2 - e2
        dissipated = self._tau_dt * (a11 * q1 * q1 + two * a12 * q1 * q2 + a22 * q2 * q2)
        overflow = ops.maximum(tank + dissipated - self._t_max, zero)
        self.tank = tank + dissipated - overflow
        d1 = self._mu1[i] + n1 - self.cmd1
        d2 = self._mu2[i] + n2 - self.cmd2
        length = ops.sqrt(d1 * d1 + d2 * d2)
        scale = self._step_max / ops.maximum(length, self._step_max)
        self.cmd1 = x1 = self.cmd1 + d1 * scale
        self.cmd2 = x2 = self.cmd2 + d2 * scale
        force_ok = f1 * f1 + f2 * f2 <= self._trip2
        command_ok = (self._lo1 <= x1) & (x1 <= self._hi1) & (self._lo2 <= x2) & (x2 <= self._hi2)
        return x1, x2, force_ok, command_ok


def make_controller(table: ControlTable, limits: SafetyLimits, tank: TankSettings | None, *,
                    ops: Any = ScalarOps, batch: int | None = None) -> TNVIC:
    """The paper's TNVIC, or the tank variant when ``tank`` is enabled."""
    if tank is not None and tank.enabled:
        return TankTNVIC(table, limits, tank, ops=ops, batch=batch)
    return TNVIC(table, limits, ops=ops, batch=batch)


@dataclass(frozen=True)
class EnergyAudit:
    """Energies of runs (J), each (B,) (or floats for one run): see the module docstring.

    injected: sum of the positive I_i; released: minus the sum of the negative I_i;
    dissipated: sum D_i; rotation: sum Rot_i (signed); net_generated: sum (I + Rot) - sum D;
    max_net_generated: the largest net over any prefix of the run (0 if never positive).
    """

    injected: FloatArray
    released: FloatArray
    dissipated: FloatArray
    rotation: FloatArray
    net_generated: FloatArray
    max_net_generated: FloatArray

    def as_attrs(self, b: int | None = None) -> dict[str, float]:
        pick = (lambda a: float(np.asarray(a).ravel()[0])) if b is None else (
            lambda a: float(np.asarray(a)[b]))
        return {"injected_j": pick(self.injected), "released_j": pick(self.released),
                "dissipated_j": pick(self.dissipated), "rotation_j": pick(self.rotation),
                "net_generated_j": pick(self.net_generated),
                "max_net_generated_j": pick(self.max_net_generated)}


def energy_audit(e: FloatArray | tuple[FloatArray, FloatArray], theta: FloatArray,
                 k_t: FloatArray, k_n: FloatArray, tau: float, dt: float, block: int = 1024,
                 k_tn: FloatArray | None = None,
                 index: NDArray[np.intp] | None = None) -> EnergyAudit:
    """Audit of runs from the world-frame deviation state ``e`` (n, [B,] 2) m, or its two
    components (e1, e2) ((n,) or (n, B) each, as the batch loop logs them), the frame
    angle each tick read ``theta`` ((n,), (n, 1) or (n, B)) rad and the applied stiffness in
    that frame ``k_t``, ``k_n`` (and the T-N coupling ``k_tn`` of the energy tank, default
    0) ((n,), (n, 1) or (n, B)) N/m, tau s, control period dt s. With ``index`` ((n, B) or
    (n, 1) table indices: the progress reference, whose runs read the schedule at their own
    phase) ``theta``, ``k_t`` and ``k_n`` are the schedule's tables and are read at it (an
    applied stiffness logged per run, (n, B), is taken as is). Tick 0 starts from e = 0
    with the stiffness and frame of tick 0. Computed in time blocks of ``block`` ticks
    (memory and cache), O(n B); each block reads its ticks and the one before once."""
    if isinstance(e, tuple):
        e1, e2 = (np.asarray(x, dtype=float) for x in e)
        e1, e2 = e1.reshape(e1.shape[0], -1), e2.reshape(e2.shape[0], -1)
    else:
        whole = np.asarray(e, dtype=float)
        whole = whole[:, None, :] if whole.ndim == 2 else whole
        e1, e2 = whole[..., 0], whole[..., 1]
    n, batch = e1.shape
    theta = np.asarray(theta, dtype=float)
    k_t, k_n = np.asarray(k_t, dtype=float), np.asarray(k_n, dtype=float)
    k_tn = None if k_tn is None else np.asarray(k_tn, dtype=float)
    idx = None if index is None else np.asarray(index).reshape(n, -1)
    # A 1-D table read at an index: cos and sin of the table once, gathered like it (the
    # same values as cos and sin of the gathered angles, without 4 n B of them).
    table_trig = (np.cos(theta), np.sin(theta)) if theta.ndim == 1 and idx is not None \
        else None

    def rows(a: FloatArray, lo: int, hi: int) -> FloatArray:
        """Ticks lo..hi-1 of a series, (hi - lo, 1 or B): a 1-D table read at ``index``,
        else a per-tick series."""
        if a.ndim == 1 and idx is not None:
            return a[idx[lo:hi]]
        return a.reshape(n, -1)[lo:hi]

    def both(a: FloatArray, lo: int, b: int, first: bool) -> tuple[FloatArray, FloatArray]:
        """This tick's and the previous tick's rows of ticks a..b-1 (tick 0 repeats itself),
        from one read of ticks lo..b-1."""
        r = rows(a, lo, b)
        return (r, np.concatenate([r[:1], r[:-1]])) if first else (r[1:], r[:-1])

    sums = {key: np.zeros(batch) for key in ("inj", "rel", "dis", "rot")}
    net = np.zeros(batch)
    worst = np.zeros(batch)

    def energy2(kt, kn, ktn, xt, xn):  # 2 x spring energy xi^T K xi in one frame
        out = kt * xt * xt + kn * xn * xn
        return out if ktn is None else out + 2.0 * ktn * xt * xn

    def terms(a: int, b: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """I_i, Rot_i and D_i (J) of ticks a..b-1, (b - a, B) each."""
        lo = max(a - 1, 0)
        first = a == 0
        cur1, cur2 = e1[a:b], e2[a:b]
        if first:
            p1, p2 = (np.concatenate([np.zeros_like(x[:1]), x[:b - 1]]) for x in (e1, e2))
        else:
            p1, p2 = e1[lo:b - 1], e2[lo:b - 1]
        if table_trig is None:
            th, th0 = both(theta, lo, b, first)
            c, s, c0, s0 = np.cos(th), np.sin(th), np.cos(th0), np.sin(th0)
        else:
            (c, c0), (s, s0) = (both(x, lo, b, first) for x in table_trig)
        (kt, kt0), (kn, kn0) = both(k_t, lo, b, first), both(k_n, lo, b, first)
        ktn, ktn0 = (None, None) if k_tn is None else both(k_tn, lo, b, first)
        pt, pn = c * p1 + s * p2, c * p2 - s * p1  # xi_prev in this tick's frame
        ot, on = c0 * p1 + s0 * p2, c0 * p2 - s0 * p1  # ... in the previous tick's frame
        before = energy2(kt0, kn0, ktn0, pt, pn)  # old stiffness, this tick's frame
        step = 0.5 * (energy2(kt, kn, ktn, pt, pn) - before)
        rot = 0.5 * (before - energy2(kt0, kn0, ktn0, ot, on))
        qt = c * cur1 + s * cur2 - pt
        qn = c * cur2 - s * cur1 - pn
        return step, rot, (tau / dt) * energy2(kt, kn, ktn, qt, qn)

    for a in range(0, n, block):
        b = min(a + block, n)
        # The per-tick terms in cache-sized pieces (the same values), summed per block.
        parts = [terms(lo, min(lo + AUDIT_PIECE, b)) for lo in range(a, b, AUDIT_PIECE)]
        step, rot, dis = (np.concatenate(x) if len(x) > 1 else x[0]
                          for x in zip(*parts, strict=True))
        sums["inj"] += np.maximum(step, 0.0).sum(axis=0)
        sums["rel"] -= np.minimum(step, 0.0).sum(axis=0)
        sums["dis"] += dis.sum(axis=0)
        sums["rot"] += rot.sum(axis=0)
        running = net + cumsum_ticks(step + rot - dis)
        worst = np.maximum(worst, running.max(axis=0))
        net = running[-1]
    return EnergyAudit(sums["inj"], sums["rel"], sums["dis"], sums["rot"], net, worst)


def cumsum_ticks(x: FloatArray) -> FloatArray:
    """``np.cumsum(x, axis=0)`` of (m, B) per-tick terms, bit for bit (the same sums, tick
    after tick, per run). numpy accumulates along axis 0 of a C-ordered array one column at
    a time, a B * 8-byte stride per step: 3x slower at B = 500 than adding whole rows, which
    is done from B >= CUMSUM_ROWS_FROM runs (below, the per-row call would cost more)."""
    if x.ndim != 2 or x.shape[1] < CUMSUM_ROWS_FROM or not x.flags.c_contiguous:
        return np.cumsum(x, axis=0)
    out = np.empty_like(x)
    if x.shape[0]:
        out[0] = x[0]
    for i in range(1, x.shape[0]):
        np.add(out[i - 1], x[i], out=out[i])
    return out


def generated_power(theta_rate: FloatArray, k_t: FloatArray, k_n: FloatArray,
                    kt_rate: FloatArray, kn_rate: FloatArray, xi_t: FloatArray,
                    xi_n: FloatArray) -> FloatArray:
    """The power (W) a varying impedance generates, 1/2 e^T K_w' e, in closed form: with
    K_w = R^T diag(k_t, k_n) R, R' = theta' J R (J = [[0, 1], [-1, 0]]),

        1/2 e^T K_w' e = 1/2 k_t' xi_t^2 + 1/2 k_n' xi_n^2 + theta' (k_t - k_n) xi_t xi_n,

    xi = R e the deviation in the TN frame (m), rates in 1/s and N/m/s. Used to test the
    discrete audit, and in docs/method.md's argument."""
    return (0.5 * kt_rate * xi_t * xi_t + 0.5 * kn_rate * xi_n * xi_n
            + theta_rate * (k_t - k_n) * xi_t * xi_n)


@dataclass(frozen=True)
class StabilityReport:
    """Where the schedule's stiffness rate breaks the Kronander-Billard condition.

    ``alpha`` 1/s, ``bound`` the largest allowed k'/k (1/s); ``spans_s`` per axis name the
    time spans (s) where k'/k >= bound; ``share`` per axis the fraction of ticks."""

    mass: float
    alpha: float
    bound: float
    spans_s: dict[str, list[tuple[float, float]]]
    share: dict[str, float]
    max_rate: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        return {"mass_kg": self.mass, "alpha_per_s": self.alpha, "bound_per_s": self.bound,
                "violation_spans_s": {k: [list(v) for v in spans]
                                      for k, spans in self.spans_s.items()},
                "violation_share": self.share, "max_k_rate_per_s": self.max_rate}


def kronander_billard(t: FloatArray, k_t: FloatArray, k_n: FloatArray, tau: float,
                      mass: float, theta: FloatArray | None = None,
                      rates: tuple[float, float] = (1.0, 1.0)) -> StabilityReport:
    """Check K_w' (1 + alpha tau) - 2 alpha K_w < 0 (negative definite), alpha = tau min(k)
    / mass, over the schedule read at every phase rate in ``rates`` = (r_min, r_max).

    The sufficient condition of Kronander & Billard 2016 for M x'' + D(t) x' + K(t) x = 0:
    some alpha > 0 with alpha M - D(t) <= 0 and K' + alpha D' - 2 alpha K < 0 for all t. With
    D = tau K (eq. 11) and M the handle's apparent mass, the largest admissible alpha is
    tau min(k) / M (derivation and assumptions in docs/method.md). In the TN frame
    R K_w' R^T = [[k_t', theta' (k_t - k_n)], [theta' (k_t - k_n), k_n']], so the condition
    is A = (1 + alpha tau) R K_w' R^T - 2 alpha diag(k_t, k_n) < 0: per axis (the diagonal,
    k'/k < 2 alpha / (1 + alpha tau): spans "t", "n") and with the frame's turn coupling
    the axes (A_11 < 0 and det A > 0: spans "frame"; needs ``theta``). Read at phase rate
    r every rate is r times the schedule's; A is affine in r, so holding at r_min and r_max
    holds at every rate between (negative definite matrices form a convex set).
    ``t`` (n,) s, ``k_t``, ``k_n`` (n,) N/m, ``theta`` (n,) rad, mass kg."""
    from rlfd_cli.control.safety import spans

    k_min = float(min(k_t.min(), k_n.min()))
    alpha = tau * k_min / mass
    gain = 1.0 + alpha * tau
    bound = 2.0 * alpha / gain
    one = k_t.shape[0] > 1

    def d(a: FloatArray) -> FloatArray:
        return np.gradient(a, t) if one else np.zeros_like(a)

    dkt, dkn = d(k_t), d(k_n)
    dth = d(theta) if theta is not None else None
    bad = {"t": np.zeros(k_t.shape, bool), "n": np.zeros(k_t.shape, bool)}
    if dth is not None:
        bad["frame"] = np.zeros(k_t.shape, bool)
    max_rate: dict[str, float] = {}
    for r in sorted(set(rates)):
        a11 = gain * r * dkt - 2.0 * alpha * k_t
        a22 = gain * r * dkn - 2.0 * alpha * k_n
        bad["t"] |= a11 >= 0
        bad["n"] |= a22 >= 0
        for axis, rate in (("t", r * dkt / k_t), ("n", r * dkn / k_n)):
            max_rate[axis] = max(max_rate.get(axis, -math.inf), float(rate.max()))
        if dth is not None:
            a12 = gain * r * dth * (k_t - k_n)
            bad["frame"] |= (a11 >= 0) | (a11 * a22 - a12 * a12 <= 0)
            max_rate["theta"] = max(max_rate.get("theta", 0.0), float(np.abs(r * dth).max()))
    out_spans = {axis: spans(mask, t) for axis, mask in bad.items()}
    share = {axis: float(mask.mean()) for axis, mask in bad.items()}
    return StabilityReport(mass, alpha, bound, out_spans, share, max_rate)
