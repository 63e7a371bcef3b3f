"""The TNVIC impedance schedule (paper eqs 6-11) from the GMR mean and covariance.

Everything is vectorised over the control time grid (1 kHz): one call turns a fitted GMM into
the arrays the controller reads at each tick.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rlfd_cli.model.gmm import GaussianMixture
from rlfd_cli.model.gmr import gmr

#: Control period T (s): the paper's 1 kHz loop.
CONTROL_PERIOD = 1e-3

#: Below this speed (m/s) the mean path counts as stationary and its direction is held.
STATIONARY_SPEED = 1e-3

#: The schedule's frame turns by at most this much per control tick (rad), and its stiffness
#: changes by at most MAX_STIFFNESS_STEP x k_max per tick (docs/method.md, "Smooth schedule").
MAX_TURN_PER_TICK = float(np.radians(3.0))
MAX_STIFFNESS_STEP = 0.01


@dataclass(frozen=True)
class Schedule:
    """Per-tick targets and impedances on the grid ``t`` (n,) s.

    mu (n, 2) m; sigma (n, 2, 2) m^2; theta (n,) rad; sigma_t, sigma_n (n,) m;
    k_t, k_n (n,) N/m; c_t, c_n (n,) N*s/m. ``f_max`` N, ``k_max`` N/m, ``tau`` s.
    """

    t: NDArray[np.float64]
    mu: NDArray[np.float64]
    sigma: NDArray[np.float64]
    theta: NDArray[np.float64]
    sigma_t: NDArray[np.float64]
    sigma_n: NDArray[np.float64]
    k_t: NDArray[np.float64]
    k_n: NDArray[np.float64]
    c_t: NDArray[np.float64]
    c_n: NDArray[np.float64]
    f_max: float
    k_max: float
    tau: float

    @property
    def dt(self) -> float:
        """Grid period in s."""
        return float(self.t[1] - self.t[0]) if self.t.shape[0] > 1 else CONTROL_PERIOD


def time_grid(t_end: float, dt: float = CONTROL_PERIOD) -> NDArray[np.float64]:
    """Control grid 0, dt, ..., t_end (s), t_end rounded to the nearest tick."""
    n = round(t_end / dt) + 1
    return np.arange(n, dtype=np.float64) * dt


def heading(mu: NDArray[np.float64], dt: float, stationary_speed: float = STATIONARY_SPEED):
    """Direction theta (n,) rad of the mean path mu (n, 2) by eq. 6, with atan2.

    theta_t = atan2(mu2_t - mu2_{t-T}, mu1_t - mu1_{t-T}) (the first tick uses the next step),
    unwrapped so that it is continuous (no 2*pi or pi jumps from the arctan branch). Where the
    path moves slower than ``stationary_speed`` (m/s) the last defined direction is held; a
    stationary start takes the first defined direction; a path that never moves gets 0.
    """
    n = mu.shape[0]
    if n < 2:
        return np.zeros(n)
    step = np.diff(mu, axis=0)
    step = np.vstack([step[:1], step])  # backward differences; tick 0 uses the first step
    moving = np.hypot(step[:, 0], step[:, 1]) > stationary_speed * dt
    if not moving.any():
        return np.zeros(n)
    raw = np.arctan2(step[:, 1], step[:, 0])
    # Index of the latest moving tick at or before each tick (the first moving one before it).
    last = np.where(moving, np.arange(n), -1)
    last = np.maximum.accumulate(last)
    last[last < 0] = int(np.argmax(moving))
    return np.unwrap(raw[last])


def _rate_limit(x: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    """x (n,) followed with at most ``step`` change per sample, in time order."""
    values = x.tolist()  # Python floats: the same doubles, without numpy's per-item cost
    previous = values[0]
    out = [previous]
    for v in values[1:]:
        previous += min(max(v - previous, -step), step)
        out.append(previous)
    return np.array(out, dtype=float)


def limit_turn(theta: NDArray[np.float64], step: float = MAX_TURN_PER_TICK):
    """theta (n,) rad with at most ``step`` rad change per tick: the mean of the heading
    rate-limited forward and backward in time (each changes by <= step a tick, so their mean
    does too). A turn faster than that (where the mean path slows below STATIONARY_SPEED and
    moves on in another direction, e.g. inside the ends blend) is spread evenly over the ticks
    before and after it instead of happening in one; a heading that turns slower is unchanged
    (the two limiters then follow it exactly)."""
    if theta.shape[0] < 2 or np.all(np.abs(np.diff(theta)) <= step):
        return theta
    forward = _rate_limit(theta, step)
    backward = _rate_limit(theta[::-1], step)[::-1]
    return 0.5 * (forward + backward)


def lipschitz_envelope(k: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    """The smallest k* >= k (n,) that changes by at most ``step`` per tick: k*(t) = max over
    s of k(s) - step |t - s| (a forward and a backward running maximum). Never softer than k,
    never above max(k)."""
    i = np.arange(k.shape[0]) * step
    forward = np.maximum.accumulate(k + i) - i
    envelope = np.maximum.accumulate((forward - i)[::-1])[::-1] + i
    return np.maximum(envelope, k)  # exactly >= k despite the rounding of +- i


def rotation(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """R (n, 2, 2) from world X1-X2 to tangent-normal T-N (eq. 7): [[c, s], [-s, c]]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)


def tangent_normal_std(sigma: NDArray[np.float64], theta: NDArray[np.float64]):
    """sigma_t, sigma_n (n,) m by eqs 9-10: rotate Sigma (n, 2, 2) into T-N, then scale
    each axis's standard deviation by sqrt(1 - rho^2) with rho the T-N correlation at each t.
    """
    r = rotation(theta)
    s_tn = r @ sigma @ np.swapaxes(r, -1, -2)
    var_t = np.maximum(s_tn[:, 0, 0], 0.0)
    var_n = np.maximum(s_tn[:, 1, 1], 0.0)
    sd_t, sd_n = np.sqrt(var_t), np.sqrt(var_n)
    denominator = sd_t * sd_n
    safe = denominator > 0
    rho = np.zeros_like(denominator)
    rho[safe] = np.clip(s_tn[safe, 0, 1] / denominator[safe], -1.0, 1.0)
    shrink = np.sqrt(1.0 - rho * rho)
    return shrink * sd_t, shrink * sd_n


def stiffness(sigma_axis: NDArray[np.float64], f_max: float, k_max: float) -> NDArray[np.float64]:
    """k (n,) N/m by eq. 8: f_max / (3 sigma), capped at k_max; sigma = 0 gives k_max.

    Where 3 sigma <= f_max / k_max the result is k_max exactly (no division, so no 1/0 and no
    rounding just above or below the cap).
    """
    three_sigma = 3.0 * np.asarray(sigma_axis, dtype=float)
    free = three_sigma * k_max > f_max
    k = np.full(three_sigma.shape, float(k_max))
    k[free] = np.minimum(f_max / three_sigma[free], k_max)
    return k


def damping(k: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """c (n,) N*s/m by eq. 11: c = tau * k."""
    return tau * np.asarray(k, dtype=float)


@dataclass(frozen=True)
class EndAnchor:
    """Where the mean path must start and end: start, end (2,) m, the blend time (s), and
    whether the demonstrations rest there."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    blend_s: float
    start_at_rest: bool
    end_at_rest: bool


def smoothstep(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quintic 0 -> 1 on [0, 1] with zero first and second derivatives at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def anchor_ends(t: NDArray[np.float64], mu: NDArray[np.float64],
                anchor: EndAnchor) -> NDArray[np.float64]:
    """mu (n, 2) bent into anchor.start at t[0] and anchor.end at t[-1]: within blend_s of
    an end, mu' = (1 - q) p + q mu with q the quintic smoothstep of the distance to that end
    over blend_s and p the end point (held, when the demonstrations rest there) or the mean
    path shifted onto it. Elsewhere mu' = mu."""
    out = mu.copy()
    q0 = smoothstep((t - t[0]) / anchor.blend_s)[:, None]
    p0 = anchor.start[None] if anchor.start_at_rest else mu + (anchor.start - mu[0])[None]
    out = (1 - q0) * p0 + q0 * out
    q1 = smoothstep((t[-1] - t) / anchor.blend_s)[:, None]
    p1 = anchor.end[None] if anchor.end_at_rest else out + (anchor.end - out[-1])[None]
    return (1 - q1) * p1 + q1 * out


def bounded_stiffness(sigma_axis: NDArray[np.float64], f_max: float, k_max: float):
    """k (n,) N/m by eq. 8 raised to its :func:`lipschitz_envelope` with a step of
    MAX_STIFFNESS_STEP x k_max per tick, and the spread sigma' (n,) m it is eq. 8 of
    (f_max / 3 k where below k_max; at most the cap's spread where at it): sigma' <= sigma."""
    k = lipschitz_envelope(stiffness(sigma_axis, f_max, k_max), MAX_STIFFNESS_STEP * k_max)
    k = np.minimum(k, k_max)
    capped = f_max / (3.0 * k_max)
    sigma = np.where(k < k_max, f_max / (3.0 * np.maximum(k, 1e-300)),
                     np.minimum(sigma_axis, capped))
    return stiffness(sigma, f_max, k_max), sigma


def build_schedule(
    gmm: GaussianMixture,
    *,
    t_end: float,
    f_max: float,
    k_max: float,
    tau: float,
    dt: float = CONTROL_PERIOD,
    anchor: EndAnchor | None = None,
) -> Schedule:
    """GMR on the control grid, then eqs 6-11: the whole schedule the controller reads. The
    heading is turn-limited (:func:`limit_turn`) and each stiffness rate-bounded
    (:func:`bounded_stiffness`, never softer than eq. 8), so that nowhere does the frame turn
    by more than 3 degrees nor k change by more than 1 % of k_max in one tick; sigma_t and
    sigma_n are stored as the spreads those stiffnesses are eq. 8 of."""
    t = time_grid(t_end, dt)
    mu, sigma = gmr(gmm.weights, gmm.means, gmm.covariances, t)
    return schedule_of(t, mu, sigma, f_max=f_max, k_max=k_max, tau=tau, dt=dt, anchor=anchor)


def schedule_of(t: NDArray[np.float64], mu: NDArray[np.float64], sigma: NDArray[np.float64],
                *, f_max: float, k_max: float, tau: float, dt: float = CONTROL_PERIOD,
                anchor: EndAnchor | None = None) -> Schedule:
    """Eqs 6-11 on a mean path and its covariance, whatever gave them: t (n,) s on the
    control grid, mu (n, 2) m, sigma (n, 2, 2) m^2 (:func:`build_schedule` gives GMR's)."""
    if anchor is not None:
        mu = anchor_ends(t, mu, anchor)
    theta = limit_turn(heading(mu, dt))
    sigma_t, sigma_n = tangent_normal_std(sigma, theta)
    k_t, sigma_t = bounded_stiffness(sigma_t, f_max, k_max)
    k_n, sigma_n = bounded_stiffness(sigma_n, f_max, k_max)
    return Schedule(
        t=t, mu=mu, sigma=sigma, theta=theta, sigma_t=sigma_t, sigma_n=sigma_n,
        k_t=k_t, k_n=k_n, c_t=damping(k_t, tau), c_n=damping(k_n, tau),
        f_max=float(f_max), k_max=float(k_max), tau=float(tau),
    )


def schedule_digest(schedule: Schedule) -> str:
    """sha256 of the arrays that define the controller's behaviour (mu, theta, k_t, k_n)."""
    h = hashlib.sha256()
    for array in (schedule.mu, schedule.theta, schedule.k_t, schedule.k_n):
        h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    h.update(repr((schedule.f_max, schedule.k_max, schedule.tau)).encode())
    return h.hexdigest()
