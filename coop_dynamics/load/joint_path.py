"""Joint paths of the closed chain in a regular parameter s in [0, 1] (the geometry a timing is put on).

A time-optimal timing (:mod:`coop_dynamics.load.time_optimal`) needs, at any s, the joint angles
q(s) and their derivatives q'(s), q''(s) with respect to the path parameter; a timing s(t) then
gives ``dq = q' ds``, ``ddq = q' dds + q'' ds^2``. The parameter must be *regular* (q' != 0 at
rest ends too): with the nominal time s = t/T of a rest-to-rest move, q' = q'' = 0 at both ends
and the timed trajectory breaks its limits inside the last intervals however fine the grid
(measured: shared/design/timing_notes.md). Two sources:

* :func:`path_from_trajectory`: a sampled joint trajectory (t, q, dq, ddq), e.g. a CSV. Between
  samples it is the quintic Hermite interpolant of (q, dq, ddq) (C2, exact for quintic pieces,
  every sample reproduced), re-parameterised by its joint-space arc length sigma(t) (Gauss-Legendre
  quadrature of |dq|), s = sigma / L. Then ``q' = L dq/|dq|`` and
  ``q'' = L^2 (ddq - (dq.ddq) dq/|dq|^2) / |dq|^2`` (the chain rule of s(t)); at a rest end
  (|dq| = 0) q', q'' are taken at s = 1e-9 from it (their limit), at a stop inside the
  trajectory 1e-9 beyond it.
* :func:`path_from_object_path`: a path of the object's pose in its own parameter (a straight move,
  or a C2 spline through waypoints), through :func:`coop_dynamics.dynamics.inverse_kinematics.closed_chain_ik`
  on a fine sampling of s (every sample's loop closed, q' and q'' from the grasp kinematics,
  eqs. 13-16), then the quintic Hermite interpolant of those samples in s: so the grid and the
  output samples of a timing see one joint path, also for redundant arms whose IK depends on the
  sample sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coop_dynamics.errors import TrajectoryError

#: Gauss-Legendre nodes and weights on [0, 1] (8 points: exact for polynomials of degree 15)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
#: distance from a rest end (in s) at which q', q'' are taken for the end itself
REST_END_OFFSET = 1e-9


class Hermite5:
    """Quintic Hermite interpolant of samples (x_k, y_k, y'_k, y''_k), y of shape ``(K, n)``.

    On [x_k, x_k+1] with h = x_k+1 - x_k and tau = (x - x_k)/h, the unique quintic matching value,
    first and second derivative at both ends (standard Hermite basis). Evaluated with its first
    two derivatives, vectorised over points by Horner's scheme.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, dy: np.ndarray, ddy: np.ndarray) -> None:
        """The per-interval coefficients of tau^0..tau^5 (raises TrajectoryError: x not increasing)."""
        self.x = np.asarray(x, dtype=float)
        if self.x.ndim != 1 or len(self.x) < 2 or not np.all(np.diff(self.x) > 0):
            raise TrajectoryError("a path needs at least two samples with an increasing parameter")
        h = np.diff(self.x)[:, None]
        y, dy, ddy = (np.asarray(v, dtype=float) for v in (y, dy, ddy))
        p0, p1 = y[:-1], y[1:]
        v0, v1 = dy[:-1] * h, dy[1:] * h
        a0, a1 = ddy[:-1] * h * h, ddy[1:] * h * h
        # coefficients of tau^0..tau^5 per interval (6, K-1, n)
        c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        self.coef = np.stack([p0, v0, 0.5 * a0, c3, c4, c5])
        self.h = h[:, 0]

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(y, dy/dx, d2y/dx2) at points ``x`` ``(M,)``, each ``(M, n)``.

        Horner's scheme from the highest power, in place over a few ``(M, n)`` buffers (one
        coefficient gathered at a time; tau spread over the joints, so every step is one flat loop):
        ``y = c0 + tau (c1 + tau (c2 + tau (c3 + tau (c4 + tau c5))))``,
        ``y' h = c1 + tau (2 c2 + tau (3 c3 + tau (4 c4 + (5 tau) c5)))``,
        ``y'' h^2 = 2 c2 + tau (6 c3 + tau (12 c4 + (20 tau) c5))``, each product and sum the
        same as written out (a few times faster at hundreds of points: a large process's temporaries
        of ``(M, 6, n)`` cost page faults).
        """
        x = np.asarray(x, dtype=float)
        k = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.h) - 1)
        n = self.coef.shape[2]
        h = np.repeat(self.h[k][:, None], n, axis=1)
        tau = np.repeat(((x - self.x[k]) / self.h[k])[:, None], n, axis=1)
        c = self.coef[5].take(k, axis=0)
        y = tau * c
        d1 = np.multiply(tau, 5.0)
        d1 *= c
        d2 = np.multiply(tau, 20.0)
        d2 *= c
        term = np.empty_like(c)
        for i, f1, f2 in ((4, 4.0, 12.0), (3, 3.0, 6.0), (2, 2.0, 2.0), (1, 1.0, 0.0), (0, 0.0, 0.0)):
            self.coef[i].take(k, axis=0, out=c)
            y += c
            if i:
                y *= tau
            if f1:  # (d1 gains f1 c_i, d2 f2 c_i; times tau but for their last terms)
                d1 += np.multiply(c, f1, out=term) if f1 != 1.0 else c
                if i > 1:
                    d1 *= tau
            if f2:
                d2 += np.multiply(c, f2, out=term)
                if i > 2:
                    d2 *= tau
        d1 /= h
        h *= h
        d2 /= h
        return y, d1, d2

    def derivative(self, x: np.ndarray) -> np.ndarray:
        """dy/dx at points ``x`` ``(M,)``, ``(M, n)``: :meth:`__call__`'s second item, the same steps alone
        (a third of the work and of the buffers)."""
        x = np.asarray(x, dtype=float)
        k = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.h) - 1)
        n = self.coef.shape[2]
        tau = np.repeat(((x - self.x[k]) / self.h[k])[:, None], n, axis=1)
        c = self.coef[5].take(k, axis=0)
        d1 = np.multiply(tau, 5.0)
        d1 *= c
        term = np.empty_like(c)
        for i, f1 in ((4, 4.0), (3, 3.0), (2, 2.0), (1, 1.0)):
            self.coef[i].take(k, axis=0, out=c)
            d1 += np.multiply(c, f1, out=term) if f1 != 1.0 else c
            if i > 1:
                d1 *= tau
        d1 /= np.repeat(self.h[k][:, None], n, axis=1)
        return d1


@dataclass
class JointPath:
    """A joint path q(s), s in [0, 1], of the closed chain (regular: q' != 0).

    Attributes:
        evaluate: s ``(M,)`` -> (q, q', q'') each ``(M, N)`` (rad, rad per unit s, rad per unit s^2).
        joint_names: the joints, config order.
        start_speed, end_speed: ds/dt of the source at s = 0 and 1 (1/s; 0 for a rest end;
            nan when the source has no timing, e.g. an object path).
        source_duration: the source trajectory's duration, s (nan without one).
        stops: the s inside (0, 1) where the source is at rest (its direction may turn there: a
            timing stops there too, :meth:`piece` by piece).
        evaluate_rate: s -> q' alone, the same values as ``evaluate(s)[1]`` (None: taken from evaluate).
    """

    evaluate: object
    joint_names: tuple[str, ...]
    start_speed: float = float("nan")
    end_speed: float = float("nan")
    source_duration: float = float("nan")
    stops: tuple[float, ...] = ()
    evaluate_rate: object = None

    def __call__(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', q'') at the parameters ``s``, each ``(M, N)``."""
        return self.evaluate(np.atleast_1d(np.asarray(s, dtype=float)))  # type: ignore[operator]

    def rate(self, s: np.ndarray) -> np.ndarray:
        """q' at the parameters ``s`` ``(M, N)``: ``self(s)[1]``, computed alone where the path can."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        if self.evaluate_rate is None:
            return self.evaluate(s)[1]  # type: ignore[operator]
        return self.evaluate_rate(s)  # type: ignore[operator]

    def piece(self, a: float, b: float) -> "JointPath":
        """The part s in [a, b] as a path of its own, s' = (s - a) / (b - a): q' and q'' scale by
        (b - a) and (b - a)^2, and are taken 1e-9 inside its ends (their limits from inside:
        at a stop the direction on either side may differ). Rest at an end that is a stop."""
        span = b - a

        def evaluate(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            s = a + span * u
            q = self.evaluate(s)[0]  # type: ignore[operator]
            inner = np.clip(s, a + REST_END_OFFSET * span, b - REST_END_OFFSET * span)
            _, d1, d2 = self.evaluate(inner)  # type: ignore[operator]
            return q, d1 * span, d2 * span * span

        return JointPath(
            evaluate,
            self.joint_names,
            self.start_speed / span if a == 0.0 else 0.0,
            self.end_speed / span if b == 1.0 else 0.0,
        )


def path_from_trajectory(
    t: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, joint_names: tuple[str, ...] = ()
) -> JointPath:
    """The geometry of a sampled joint trajectory, by arc length (see the module docstring).

    Raises:
        TrajectoryError: fewer than two samples, time not increasing, or no motion at all.
    """
    t = np.asarray(t, dtype=float)
    herm = Hermite5(t, q, dq, ddq)
    # arc length at the samples: Gauss-Legendre per interval on the Hermite's |dq|
    nodes = (t[:-1, None] + herm.h[:, None] * _GL_X[None, :]).reshape(-1)
    speed = np.linalg.norm(herm(nodes)[1], axis=1).reshape(len(herm.h), -1)
    sigma = np.concatenate([[0.0], np.cumsum(speed @ _GL_W * herm.h)])
    length = float(sigma[-1])
    if not length > 0 or not np.isfinite(length):
        raise TrajectoryError("the trajectory does not move: a timing needs a path of non-zero length")

    def arc(tt: np.ndarray, k: np.ndarray) -> np.ndarray:
        """sigma(tt) for tt in sample interval k."""
        span = tt - t[k]
        pts = (t[k][:, None] + span[:, None] * _GL_X[None, :]).reshape(-1)
        sp = np.linalg.norm(herm(pts)[1], axis=1).reshape(len(tt), -1)
        return sigma[k] + sp @ _GL_W * span

    def time_of(s: np.ndarray) -> np.ndarray:
        """t with sigma(t) = s L: bisection then safeguarded Newton inside the sample interval."""
        target = np.clip(s, 0.0, 1.0) * length
        k = np.clip(np.searchsorted(sigma, target, side="right") - 1, 0, len(herm.h) - 1)
        lo, hi = t[k].copy(), t[k + 1].copy()
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            below = arc(mid, k) < target
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        tt = 0.5 * (lo + hi)
        for _ in range(6):
            f = arc(tt, k) - target
            d = np.linalg.norm(herm(tt)[1], axis=1)
            step = np.where(d > 0, f / np.where(d > 0, d, 1.0), 0.0)
            tt = np.clip(tt - step, lo, hi)
        return tt

    def evaluate(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', q'') at arc-length fractions ``s`` (the module docstring's chain rule)."""
        q_s = herm(time_of(s))[0]
        # derivatives: at a rest end their limit, from s = REST_END_OFFSET inside
        s_d = np.clip(s, REST_END_OFFSET, 1.0 - REST_END_OFFSET)
        _, v, a = herm(time_of(s_d))
        vn2 = np.sum(v * v, axis=1)[:, None]
        still = vn2[:, 0] <= 0.0
        if np.any(still):  # a stop inside the trajectory: the path's direction from just beyond it
            _, v[still], a[still] = herm(time_of(np.minimum(s_d[still] + REST_END_OFFSET, 1.0 - REST_END_OFFSET)))
            vn2 = np.sum(v * v, axis=1)[:, None]
        dq_s = length * v / np.sqrt(vn2)
        ddq_s = length**2 * (a - np.sum(v * a, axis=1)[:, None] * v / vn2) / vn2
        return q_s, dq_s, ddq_s

    rates = np.linalg.norm(np.asarray(dq, dtype=float), axis=1)
    v_ends = rates[[0, -1]] / length
    at_rest = rates <= 1e-12 * np.max(rates)
    inside = sigma / length
    stops = sorted({round(float(x), 15) for x in inside[1:-1][at_rest[1:-1]] if 1e-6 < x < 1 - 1e-6})
    return JointPath(
        evaluate, tuple(joint_names), float(v_ends[0]), float(v_ends[1]), float(t[-1] - t[0]), tuple(stops)
    )


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    """SO(3)'s left Jacobian J_l(phi) ``(M, 3, 3)``: d/ds exp(phi) = [J_l phi']x exp(phi)."""
    from coop_dynamics.model.rotations import skew

    th = np.linalg.norm(phi, axis=-1)[:, None, None]
    k = skew(phi)
    small = th < 1e-6
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    b = np.where(small, 1.0 / 6 - th**2 / 120, (ths - np.sin(ths)) / ths**3)
    return np.eye(3) + a * k + b * (k @ k)


def pose_waypoint_path(positions: np.ndarray, rotations: np.ndarray, length_scale: float = 0.1):
    """A C2 object path through pose waypoints, as a function of its parameter s in [0, 1].

    The positions of C and the rotation vectors phi_k = log(R_0^T R_k) are natural cubic splines
    of the normalised chord length (|dp|^2 + (length_scale |dphi|)^2)^(1/2) between waypoints (two
    waypoints: the straight move, R(s) = R_0 exp(s phi_1)). Returns ``s -> (position (M, 3),
    rotation (M, 3, 3), velocity [v; w] (M, 6), acceleration [a; dw] (M, 6))``, all d/ds, world
    frame: ``w = R_0 J_l(phi) phi'`` and its derivative by central differences (h = 1e-6, error
    ~1e-10).

    Raises:
        TrajectoryError: fewer than two waypoints or two equal ones.
    """
    from scipy.interpolate import CubicSpline

    from coop_dynamics.model.rotations import rotation_exp, rotation_log

    p = np.asarray(positions, dtype=float)
    rots = np.asarray(rotations, dtype=float)
    if len(p) < 2:
        raise TrajectoryError("a pose path needs at least two waypoints")
    phi = rotation_log(np.swapaxes(rots[0], -1, -2)[None] @ rots)
    chord = np.sqrt(np.sum(np.diff(p, axis=0) ** 2, 1) + length_scale**2 * np.sum(np.diff(phi, axis=0) ** 2, 1))
    if np.any(chord <= 1e-12):
        k = int(np.argmax(chord <= 1e-12))
        raise TrajectoryError(f"pose waypoints {k + 1} and {k + 2} are the same: a path must move")
    u = np.concatenate([[0.0], np.cumsum(chord)]) / np.sum(chord)
    sp = CubicSpline(u, np.concatenate([p, phi], axis=1), bc_type="natural")
    r0 = rots[0]

    def omega(s: np.ndarray) -> np.ndarray:
        f, d = sp(s), sp(s, 1)
        return np.einsum("ij,mjk,mk->mi", r0, _left_jacobian(f[:, 3:]), d[:, 3:])

    def pose(s: np.ndarray):
        s = np.asarray(s, dtype=float)
        f, d1, d2 = sp(s), sp(s, 1), sp(s, 2)
        rot = r0 @ rotation_exp(f[:, 3:])
        h = 1e-6
        w = omega(s)
        dw = (omega(s + h) - omega(s - h)) / (2 * h)
        return f[:, :3], rot, np.concatenate([d1[:, :3], w], 1), np.concatenate([d2[:, :3], dw], 1)

    return pose


def path_from_object_path(system, pose, samples: int = 2001, q_start: np.ndarray | None = None) -> JointPath:
    """The joint path that carries the object along ``pose`` (:func:`pose_waypoint_path`'s form).

    ``samples`` poses at even s go through ``closed_chain_ik`` (from ``q_start``, default the
    config's initial positions); the path between them is their quintic Hermite interpolant in s.

    Raises:
        TrajectoryError, SingularConfigurationError: a pose out of reach, a singular Jacobian.
    """
    from coop_dynamics.dynamics.inverse_kinematics import closed_chain_ik
    from coop_dynamics.dynamics.trajectory import ObjectPath

    s = np.linspace(0.0, 1.0, int(samples))
    pos, rot, vel, acc = pose(s)
    traj = closed_chain_ik(system, ObjectPath(s, pos, rot, vel, acc), q_start)
    herm = Hermite5(s, traj.q, traj.dq, traj.ddq)
    return JointPath(
        lambda x: herm(np.clip(x, 0.0, 1.0)),
        tuple(system.joint_names),
        evaluate_rate=lambda x: herm.derivative(np.clip(x, 0.0, 1.0)),
    )
