"""One sample of a planar closed chain in plain Python floats: the per-message and per-step path.

numpy's per-call overhead (about a microsecond) dominates arrays of three to nine numbers, so
the simulator's RK4 stages and the id_node's per-message computation use this scalar
evaluation of exactly the same equations when the system is planar:

* the arm terms I_m, Re_m by the planar recursive Gibbs-Appell recursion of
  :mod:`coop_dynamics.planar` (running sums of angles, positions and centripetal accelerations),
* the closed-chain forward dynamics of :mod:`coop_dynamics.closed_chain` (eqs. 20-27; the
  merged inertia I~ is block diagonal, so each arm's block is solved on its own),
* the inverse dynamics of :mod:`coop_dynamics.distribution` (eqs. 28-35),
* the internal wrench from ``W_k F_k = F_C / r + F_I,k`` (eq. 8 with the equal-share W^+).

Tests hold every output equal to the vectorised modules to 1e-12.
"""
from __future__ import annotations

from math import cos, sin

import numpy as np

from .errors import SingularConfigurationError
from .model import System
from .planar import planar_constants


def _solve3(a: list[list[float]], b: list[list[float]], what: str) -> list[list[float]]:
    """``a x = b`` for a 3 x 3 ``a`` by its adjugate (the common case: three-joint planar arms)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = max(abs(a00), abs(a01), abs(a02), abs(a10), abs(a11), abs(a12), abs(a20), abs(a21), abs(a22))
    if not abs(det) > 1e-13 * scale * scale * scale:
        raise SingularConfigurationError(what, float("inf"))
    inv = 1.0 / det
    i00, i01, i02 = c00 * inv, (a02 * a21 - a01 * a22) * inv, (a01 * a12 - a02 * a11) * inv
    i10, i11, i12 = c01 * inv, (a00 * a22 - a02 * a20) * inv, (a02 * a10 - a00 * a12) * inv
    i20, i21, i22 = c02 * inv, (a01 * a20 - a00 * a21) * inv, (a00 * a11 - a01 * a10) * inv
    b0, b1, b2 = b
    return [[i00 * x + i01 * y + i02 * z for x, y, z in zip(b0, b1, b2)],
            [i10 * x + i11 * y + i12 * z for x, y, z in zip(b0, b1, b2)],
            [i20 * x + i21 * y + i22 * z for x, y, z in zip(b0, b1, b2)]]


def _solve(a: list[list[float]], b: list[list[float]], what: str) -> list[list[float]]:
    """Solve ``a x = b`` (b: rows of several right-hand sides) by Gaussian elimination, partial pivoting."""
    n = len(a)
    if n == 3:
        return _solve3(a, b, what)
    m = [row[:] + brow[:] for row, brow in zip(a, b)]
    width = len(m[0])
    scale = max(abs(v) for row in a for v in row) or 1.0
    for col in range(n):
        piv = max(range(col, n), key=lambda r: abs(m[r][col]))
        if abs(m[piv][col]) <= 1e-14 * scale:
            raise SingularConfigurationError(what, float("inf"))
        if piv != col:
            m[col], m[piv] = m[piv], m[col]
        prow = m[col]
        inv = 1.0 / prow[col]
        for r in range(col + 1, n):
            row = m[r]
            f = row[col] * inv
            if f != 0.0:
                for c in range(col, width):
                    row[c] -= f * prow[c]
    x = [[0.0] * (width - n) for _ in range(n)]
    for r in range(n - 1, -1, -1):
        row = m[r]
        inv = 1.0 / row[r]
        xr = x[r]
        for c in range(width - n):
            acc = row[n + c]
            for k in range(r + 1, n):
                acc -= row[k] * x[k][c]
            xr[c] = acc * inv
    return x


_SAMPLES: dict[int, tuple] = {}


class _ArmConsts:
    __slots__ = ("n", "psi", "bx", "by", "gamma", "sigma", "ox", "oy", "cx", "cy", "mass", "izz", "tx", "ty",
                 "tool_yaw", "gx", "gy", "grasp_yaw")


class PlanarSample:
    """Scalar per-sample evaluator of a planar system (see the module docstring).

    Build once per system; the methods take and return plain sequences / numpy vectors of
    length N. Construct with :meth:`for_system`, which returns None when the system is not
    planar in the sense of :func:`coop_dynamics.planar.planar_constants`.
    """

    def __init__(self, system: System) -> None:
        c = planar_constants(system)
        if c is None:
            raise ValueError("PlanarSample needs a planar system (all joint axes along world z)")
        self.system = system
        self.r = len(system.arms)
        self.n = c.n
        self.arms = []
        for k in range(self.r):
            a = _ArmConsts()
            a.n = c.n
            a.psi = float(c.psi[k])
            a.bx, a.by = (float(v) for v in c.base[k])
            a.gamma = [float(v) for v in c.gamma[k]]
            a.sigma = [float(v) for v in c.sigma[k]]
            a.ox = [float(v) for v in c.origin[k, :, 0]]
            a.oy = [float(v) for v in c.origin[k, :, 1]]
            a.cx = [float(v) for v in c.com[k, :, 0]]
            a.cy = [float(v) for v in c.com[k, :, 1]]
            a.mass = [float(v) for v in c.mass[k]]
            a.izz = [[float(v) for v in row] for row in c.izz_matrix[k]]
            a.tx, a.ty = (float(v) for v in c.tool[k])
            a.tool_yaw = float(c.tool_yaw[k])
            a.gx, a.gy = (float(v) for v in c.grasp[k])
            a.grasp_yaw = float(c.grasp_yaw[k])
            self.arms.append(a)
        self.gravity = (float(system.gravity[0]), float(system.gravity[1]))
        self.set_object(system.obj.mass, float(system.obj.inertia[2, 2]))

    def set_object(self, mass: float, izz: float) -> None:
        """Change the object's mass and inertia about z (the payload)."""
        self.m_obj = float(mass)
        self.izz_obj = float(izz)

    @classmethod
    def for_system(cls, system: System) -> "PlanarSample | None":
        return cls(system) if planar_constants(system) is not None else None

    @classmethod
    def cached(cls, system: System) -> "PlanarSample | None":
        """A shared evaluator for ``system``'s arms (built once), set to ``system``'s object."""
        hit = _SAMPLES.get(id(system.arms))
        if hit is None or hit[0] is not system.arms:
            hit = (system.arms, cls.for_system(system))
            _SAMPLES[id(system.arms)] = hit
        ps = hit[1]
        if ps is not None:
            ps.gravity = (float(system.gravity[0]), float(system.gravity[1]))
            ps.set_object(system.obj.mass, float(system.obj.inertia[2, 2]))
        return ps

    # ------------------------------------------------------------------ arm terms

    def _arm(self, a: _ArmConsts, q, dq):
        """Per-arm terms: M (n x n), Re (n), J rows (jx, jy, jw), jdq (ax, ay), v (vx, vy, w), s, ee, phi_e."""
        n = a.n
        gxw, gyw = self.gravity
        prev = a.psi
        x, y = a.bx, a.by
        px, py, cxs, cys, ws = [], [], [], [], []
        w = 0.0
        for i in range(n):
            cp, sp = cos(prev), sin(prev)
            x += cp * a.ox[i] - sp * a.oy[i]
            y += sp * a.ox[i] + cp * a.oy[i]
            prev = prev + a.gamma[i] + a.sigma[i] * q[i]
            ci, si = cos(prev), sin(prev)
            px.append(x)
            py.append(y)
            cxs.append(x + ci * a.cx[i] - si * a.cy[i])
            cys.append(y + si * a.cx[i] + ci * a.cy[i])
            w += a.sigma[i] * dq[i]
            ws.append(w)
        cn, sn = cos(prev), sin(prev)
        ex = x + cn * a.tx - sn * a.ty
        ey = y + sn * a.tx + cn * a.ty
        phi_e = prev + a.tool_yaw
        sig = a.sigma
        jx = [-sig[j] * (ey - py[j]) for j in range(n)]
        jy = [sig[j] * (ex - px[j]) for j in range(n)]
        # bias accelerations: running sums of centripetal terms
        apx, apy = [0.0] * n, [0.0] * n
        for i in range(1, n):
            w2 = ws[i - 1] * ws[i - 1]
            apx[i] = apx[i - 1] - w2 * (px[i] - px[i - 1])
            apy[i] = apy[i - 1] - w2 * (py[i] - py[i - 1])
        mass = a.mass
        # COM partials d a_ci / d ddq_j = sigma_j z x (c_i - p_j) = (-sigma_j dy, sigma_j dx), j <= i;
        # I += m_i Jv_i^T Jv_i (upper triangle, mirrored below), Re -= m_i Jv_i^T a_ci|ddq=0
        m_ = [row[:] for row in a.izz]
        re = [0.0] * n
        for i in range(n):
            w2 = ws[i] * ws[i]
            cxi, cyi = cxs[i], cys[i]
            acx = apx[i] - w2 * (cxi - px[i]) - gxw
            acy = apy[i] - w2 * (cyi - py[i]) - gyw
            mi = mass[i]
            u = [sig[j] * (cxi - px[j]) for j in range(i + 1)]
            v = [sig[j] * (cyi - py[j]) for j in range(i + 1)]
            for j in range(i + 1):
                uj, vj = mi * u[j], mi * v[j]
                re[j] += vj * acx - uj * acy
                row = m_[j]
                for k in range(j, i + 1):
                    row[k] += uj * u[k] + vj * v[k]
        for j in range(n):
            for k in range(j + 1, n):
                m_[k][j] = m_[j][k] + (a.izz[k][j] - a.izz[j][k])
        w2 = ws[-1] * ws[-1]
        aex = apx[-1] - w2 * (ex - px[-1])
        aey = apy[-1] - w2 * (ey - py[-1])
        vx = sum(jx[j] * dq[j] for j in range(n))
        vy = sum(jy[j] * dq[j] for j in range(n))
        ce, se = cos(phi_e), sin(phi_e)
        sx = ce * a.gx - se * a.gy
        sy = se * a.gx + ce * a.gy
        return m_, re, (jx, jy, sig), (aex, aey), (vx, vy, ws[-1]), (sx, sy), (ex, ey), phi_e

    def terms(self, q, dq):
        """All arm terms at ``(q, dq)`` (sequences of N floats)."""
        n = self.n
        return [self._arm(a, q[k * n:(k + 1) * n], dq[k * n:(k + 1) * n]) for k, a in enumerate(self.arms)]

    # ------------------------------------------------------------------ shared closed-chain pieces

    def _object(self, t):
        """J_c (3 rows of n), c1 (3), omega, object mass terms from arm 1's terms."""
        _, _, (jx, jy, jw), (aex, aey), _, (sx, sy), _, _ = t[0]
        w = t[0][4][2]
        jc = ([jx[j] - sy * jw[j] for j in range(self.n)], [jy[j] + sx * jw[j] for j in range(self.n)], list(jw))
        w2 = w * w
        c1 = (aex - w2 * sx, aey - w2 * sy, 0.0)
        return jc, c1, w

    # ------------------------------------------------------------------ forward dynamics

    def forward_dynamics(self, q, dq, tau, t=None):
        """Closed-chain forward dynamics (eqs. 20-27) of one sample.

        Returns:
            (ddq list of N, grasp wrenches list of r (fx, fy, nz)).
        """
        n, r = self.n, self.r
        t = self.terms(q, dq) if t is None else t
        jc, c1, w = self._object(t)
        w2 = w * w
        m, izz = self.m_obj, self.izz_obj
        hc0, hc1 = -m * self.gravity[0], -m * self.gravity[1]
        # merged arm-1 block
        m1, re1 = t[0][0], t[0][1]
        u = (m * c1[0] + hc0, m * c1[1] + hc1, izz * c1[2])
        blocks, rhs = [], []
        for k in range(r):
            mk, rek = t[k][0], t[k][1]
            if k == 0:
                mk = [[m1[i][j] + m * (jc[0][i] * jc[0][j] + jc[1][i] * jc[1][j]) + izz * jc[2][i] * jc[2][j]
                       for j in range(n)] for i in range(n)]
                rek = [re1[i] - (jc[0][i] * u[0] + jc[1][i] * u[1] + jc[2][i] * u[2]) for i in range(n)]
            blocks.append(mk)
            rhs.append([rek[i] + tau[k * n + i] for i in range(n)])
        nc = 3 * (r - 1)
        # Lambda^T by blocks: lt[k] is n x nc (arm k's rows of Lambda^T); gamma
        lt = [[[0.0] * nc for _ in range(n)] for _ in range(r)]
        gam = [0.0] * nc
        for k in range(1, r):
            _, _, (jx, jy, jw), (aex, aey), _, (sx, sy), _, _ = t[k]
            base = 3 * (k - 1)
            for i in range(n):
                # -W_k^T J_c : rows (X0 + sy X2, X1 - sx X2, X2)
                lt[0][i][base] = -(jc[0][i] + sy * jc[2][i])
                lt[0][i][base + 1] = -(jc[1][i] - sx * jc[2][i])
                lt[0][i][base + 2] = -jc[2][i]
                lt[k][i][base] = jx[i]
                lt[k][i][base + 1] = jy[i]
                lt[k][i][base + 2] = jw[i]
            gam[base] = c1[0] + sy * c1[2] + w2 * sx - aex
            gam[base + 1] = c1[1] - sx * c1[2] + w2 * sy - aey
            gam[base + 2] = c1[2]
        # I~^-1 [rhs, Lambda^T], block by block
        inv_rhs, inv_lt = [], []
        for k in range(r):
            sol = _solve(blocks[k], [[rhs[k][i]] + lt[k][i] for i in range(n)], "I~ (merged inertia)")
            inv_rhs.append([row[0] for row in sol])
            inv_lt.append([row[1:] for row in sol])
        # Schur complement S = Lambda I~^-1 Lambda^T and its right-hand side
        s_mat = [[0.0] * nc for _ in range(nc)]
        s_rhs = [-g for g in gam]
        for k in range(r):
            ltk, ilk, irk = lt[k], inv_lt[k], inv_rhs[k]
            for i in range(n):
                row_l = ltk[i]
                row_il = ilk[i]
                xr = irk[i]
                for a_ in range(nc):
                    la = row_l[a_]
                    if la != 0.0:
                        s_rhs[a_] += la * xr
                        sr = s_mat[a_]
                        for b_ in range(nc):
                            sr[b_] += la * row_il[b_]
        f = [row[0] for row in _solve(s_mat, [[v] for v in s_rhs], "Lambda I~^-1 Lambda^T (grasp constraint)")]
        ddq = []
        for k in range(r):
            for i in range(n):
                ddq.append(inv_rhs[k][i] - sum(inv_lt[k][i][b_] * f[b_] for b_ in range(nc)))
        # object wrench and F_1
        acc = [sum(jc[a_][j] * ddq[j] for j in range(n)) + c1[a_] for a_ in range(3)]
        y = (m * acc[0] + hc0, m * acc[1] + hc1, izz * acc[2])
        tot = list(y)
        wrenches = [None] * r
        for k in range(1, r):
            sx, sy = t[k][5]
            fk = (f[3 * (k - 1)], f[3 * (k - 1) + 1], f[3 * (k - 1) + 2])
            wrenches[k] = fk
            tot[0] -= fk[0]
            tot[1] -= fk[1]
            tot[2] -= sy * fk[0] - sx * fk[1] + fk[2]
        sx1, sy1 = t[0][5]
        wrenches[0] = (tot[0], tot[1], -sy1 * tot[0] + sx1 * tot[1] + tot[2])
        return ddq, wrenches

    # ------------------------------------------------------------------ inverse dynamics

    def inverse_dynamics(self, q, dq, ddq, method: str, weights=None, t=None):
        """Inverse dynamics (eqs. 28-35) of one sample.

        Returns:
            (tau list of N, grasp wrenches list of r (fx, fy, nz), internal wrench list of 3 (r - 1),
             object wrench Y (3), object acceleration (3)).
        """
        n, r = self.n, self.r
        t = self.terms(q, dq) if t is None else t
        jc, c1, _ = self._object(t)
        m, izz = self.m_obj, self.izz_obj
        acc = [sum(jc[a_][j] * ddq[j] for j in range(n)) + c1[a_] for a_ in range(3)]
        y = (m * (acc[0] - self.gravity[0]), m * (acc[1] - self.gravity[1]), izz * acc[2])
        inv_r = 1.0 / r
        tau0, f0 = [], []
        for k in range(r):
            mk, rek, (jx, jy, jw), _, _, (sx, sy), _, _ = t[k]
            fk = (inv_r * y[0], inv_r * y[1], inv_r * (-sy * y[0] + sx * y[1] + y[2]))
            f0.append(fk)
            dk = ddq[k * n:(k + 1) * n]
            for i in range(n):
                tau0.append(sum(mk[i][j] * dk[j] for j in range(n)) - rek[i]
                            + jx[i] * fk[0] + jy[i] * fk[1] + jw[i] * fk[2])
        if method == "zero_internal":
            tau, forces = tau0, f0
        elif method == "optimal":
            wq = [1.0] * (n * r) if weights is None else [float(v) for v in weights]
            nc = 3 * (r - 1)
            # G = J^T V: arm 0 rows get -J_0^T W_0^-1 in every block, arm k rows J_k^T W_k^-1 in block k
            g = [[0.0] * nc for _ in range(n * r)]
            jtw = []
            for k in range(r):
                _, _, (jx, jy, jw), _, _, (sx, sy), _, _ = t[k]
                # J^T W^-1, W^-1 = [[1,0,0],[0,1,0],[-sy, sx, 1]]
                jtw.append([(jx[i] - sy * jw[i], jy[i] + sx * jw[i], jw[i]) for i in range(n)])
            for k in range(1, r):
                base = 3 * (k - 1)
                for i in range(n):
                    a0 = jtw[0][i]
                    ak = jtw[k][i]
                    for c in range(3):
                        g[i][base + c] = -a0[c]
                        g[k * n + i][base + c] = ak[c]
            gqg = [[sum(g[i][a_] * wq[i] * g[i][b_] for i in range(n * r)) for b_ in range(nc)] for a_ in range(nc)]
            gqt = [[-sum(g[i][a_] * wq[i] * tau0[i] for i in range(n * r))] for a_ in range(nc)]
            z = [row[0] for row in _solve(gqg, gqt, "G^T Q G (optimal distribution)")]
            tau = [tau0[i] + sum(g[i][b_] * z[b_] for b_ in range(nc)) for i in range(n * r)]
            forces = [list(fk) for fk in f0]
            for k in range(1, r):
                base = 3 * (k - 1)
                zk = z[base:base + 3]
                for kk, sign in ((0, -1.0), (k, 1.0)):
                    sx, sy = t[kk][5]
                    # V block = +-W^-1
                    forces[kk][0] += sign * zk[0]
                    forces[kk][1] += sign * zk[1]
                    forces[kk][2] += sign * (-sy * zk[0] + sx * zk[1] + zk[2])
            forces = [tuple(fk) for fk in forces]
        else:
            raise ValueError(f"unknown distribution method {method!r}; expected zero_internal or optimal")
        internal = internal_wrench_planar([t[k][5] for k in range(r)], forces)
        return tau, forces, internal, y, acc

    # ------------------------------------------------------------------ object-level control helpers

    def joint_accelerations(self, t, dq, a_obj):
        """``J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m`` for every arm (planar rows of ``a_obj``)."""
        n = self.n
        w = t[0][4][2]
        w2 = w * w
        out = []
        for k in range(self.r):
            _, _, (jx, jy, jw), (aex, aey), _, (sx, sy), _, _ = t[k]
            rhs = [a_obj[0] + sy * a_obj[2] + w2 * sx - aex, a_obj[1] - sx * a_obj[2] + w2 * sy - aey, a_obj[2]]
            if n == 3:
                sol = _solve([list(jx), list(jy), list(jw)], [[v] for v in rhs], f"J[{self.system.arms[k].name}]")
                out.extend(row[0] for row in sol)
            else:
                jac = np.array([jx, jy, jw])
                out.extend(np.linalg.pinv(jac) @ np.array(rhs))
        return out


def internal_wrench_planar(s_list, forces):
    """F_I of eq. 8 from ``W_k F_k = F_C / r + F_I,k`` (k = 2..r), planar wrenches (fx, fy, nz)."""
    r = len(forces)
    wf = []
    for (sx, sy), fk in zip(s_list, forces):
        wf.append((fk[0], fk[1], sy * fk[0] - sx * fk[1] + fk[2]))
    fc = [sum(v[c] for v in wf) / r for c in range(3)]
    out = []
    for k in range(1, r):
        out.extend(wf[k][c] - fc[c] for c in range(3))
    return out


def loop_violation_planar(ps: PlanarSample, t) -> float:
    """Largest disagreement between the arms on the object's pose and twist (m, rad, m/s, rad/s)."""
    worst = 0.0
    ref = None
    for k, tk in enumerate(t):
        (ex, ey), (sx, sy), phi_e = tk[6], tk[5], tk[7]
        vx, vy, w = tk[4]
        pose = (ex + sx, ey + sy, phi_e + ps.arms[k].grasp_yaw)
        vel = (vx - sy * w, vy + sx * w, w)
        if ref is None:
            ref = (pose, vel)
            continue
        dphi = pose[2] - ref[0][2]
        worst = max(worst, abs(pose[0] - ref[0][0]), abs(pose[1] - ref[0][1]), abs(sin(dphi)), 1.0 - cos(dphi),
                    abs(vel[0] - ref[1][0]), abs(vel[1] - ref[1][1]), abs(vel[2] - ref[1][2]))
    return worst
