/*
 * Compiled per-step path of a planar closed chain: the plant's RK4 step in C.
 *
 * The same equations as coop_dynamics/planar_sample.py (PlanarSample._arm, _object and
 * forward_dynamics), written out over C arrays so that one RK4 step of the paper's two
 * three-joint arms costs microseconds instead of the ~0.7 ms of the Python scalar path:
 *
 *   - arm terms by the planar recursive Gibbs-Appell recursion: running sums of angles,
 *     joint positions and centripetal accelerations; I_m = sum m_i Jv_i^T Jv_i + Izz terms,
 *     Re_m = -sum m_i Jv_i^T a_ci|ddq=0 (paper eqs. 11-16 specialised to the plane),
 *   - the object merged into arm 1 (eqs. 20-23) and the grasp constraints Lambda ddq = gamma
 *     of the other arms (eqs. 24-25), solved by the Schur complement of the block-diagonal
 *     merged inertia (eqs. 26-27),
 *   - classical RK4 with the torques held over the step, then the loop-closure violation of
 *     the new state (largest disagreement of the arms on the object's pose and twist).
 *
 * No numpy headers: every array is a C-contiguous float64 buffer (numpy arrays pass as they
 * are). The constants are one flat buffer built by coop_dynamics/compiled_kernel.py:
 *   [n, r, gravity_x, gravity_y, object_mass, object_izz,
 *    then per arm: psi, base_x, base_y, tool_x, tool_y, tool_yaw, grasp_x, grasp_y, grasp_yaw,
 *                  gamma[n], sigma[n], origin_x[n], origin_y[n], com_x[n], com_y[n], mass[n],
 *                  izz_matrix[n*n]]
 * The test test/test_compiled_kernel.py holds every output equal to the Python path (1e-12).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define MAXN 16            /* joints per arm */
#define MAXR 8             /* arms */
#define MAXC (3 * (MAXR - 1))
#define HEADER 6

enum { OK = 0, SINGULAR_BLOCK = 1, SINGULAR_SCHUR = 2, BAD_SIZES = 3, NON_FINITE = 4 };

typedef struct {
    double m[MAXN][MAXN];  /* I_m */
    double re[MAXN];       /* Re_m */
    double jx[MAXN], jy[MAXN];
    const double *jw;      /* = sigma */
    double aex, aey;       /* end-effector bias acceleration */
    double vx, vy, w;      /* end-effector twist */
    double sx, sy;         /* end effector -> grasp point (object reference) */
    double ex, ey, phi_e;  /* end-effector pose */
} ArmTerms;

typedef struct {
    int n, r;
    double gx, gy, m_obj, izz_obj;
    const double *arm[MAXR];
} Consts;

static int arm_block(int n) { return 9 + 7 * n + n * n; }

static int unpack(const double *c, Py_ssize_t len, Consts *k)
{
    if (len < HEADER) return BAD_SIZES;
    k->n = (int)c[0];
    k->r = (int)c[1];
    if (k->n < 1 || k->n > MAXN || k->r < 1 || k->r > MAXR) return BAD_SIZES;
    if (len != HEADER + (Py_ssize_t)k->r * arm_block(k->n)) return BAD_SIZES;
    k->gx = c[2];
    k->gy = c[3];
    k->m_obj = c[4];
    k->izz_obj = c[5];
    for (int a = 0; a < k->r; a++) k->arm[a] = c + HEADER + a * arm_block(k->n);
    return OK;
}

/* PlanarSample._arm */
static void arm_terms(const Consts *k, const double *ac, const double *q, const double *dq, ArmTerms *t)
{
    const int n = k->n;
    const double psi = ac[0], tx = ac[3], ty = ac[4], tool_yaw = ac[5], gxp = ac[6], gyp = ac[7];
    const double *gamma = ac + 9, *sig = gamma + n, *ox = sig + n, *oy = ox + n, *cx = oy + n, *cy = cx + n,
                 *mass = cy + n, *izz = mass + n;
    double px[MAXN], py[MAXN], cxs[MAXN], cys[MAXN], ws[MAXN], apx[MAXN], apy[MAXN], u[MAXN], v[MAXN];
    double prev = psi, x = ac[1], y = ac[2], w = 0.0;
    for (int i = 0; i < n; i++) {
        double cp = cos(prev), sp = sin(prev);
        x += cp * ox[i] - sp * oy[i];
        y += sp * ox[i] + cp * oy[i];
        prev = prev + gamma[i] + sig[i] * q[i];
        double ci = cos(prev), si = sin(prev);
        px[i] = x;
        py[i] = y;
        cxs[i] = x + ci * cx[i] - si * cy[i];
        cys[i] = y + si * cx[i] + ci * cy[i];
        w += sig[i] * dq[i];
        ws[i] = w;
    }
    double cn = cos(prev), sn = sin(prev);
    double ex = x + cn * tx - sn * ty, ey = y + sn * tx + cn * ty;
    t->ex = ex;
    t->ey = ey;
    t->phi_e = prev + tool_yaw;
    for (int j = 0; j < n; j++) {
        t->jx[j] = -sig[j] * (ey - py[j]);
        t->jy[j] = sig[j] * (ex - px[j]);
    }
    t->jw = sig;
    apx[0] = apy[0] = 0.0;
    for (int i = 1; i < n; i++) {
        double w2 = ws[i - 1] * ws[i - 1];
        apx[i] = apx[i - 1] - w2 * (px[i] - px[i - 1]);
        apy[i] = apy[i - 1] - w2 * (py[i] - py[i - 1]);
    }
    for (int j = 0; j < n; j++) {
        memcpy(t->m[j], izz + j * n, sizeof(double) * n);
        t->re[j] = 0.0;
    }
    for (int i = 0; i < n; i++) {
        double w2 = ws[i] * ws[i];
        double cxi = cxs[i], cyi = cys[i];
        double acx = apx[i] - w2 * (cxi - px[i]) - k->gx;
        double acy = apy[i] - w2 * (cyi - py[i]) - k->gy;
        double mi = mass[i];
        for (int j = 0; j <= i; j++) {
            u[j] = sig[j] * (cxi - px[j]);
            v[j] = sig[j] * (cyi - py[j]);
        }
        for (int j = 0; j <= i; j++) {
            double uj = mi * u[j], vj = mi * v[j];
            t->re[j] += vj * acx - uj * acy;
            for (int l = j; l <= i; l++) t->m[j][l] += uj * u[l] + vj * v[l];
        }
    }
    for (int j = 0; j < n; j++)
        for (int l = j + 1; l < n; l++) t->m[l][j] = t->m[j][l] + (izz[l * n + j] - izz[j * n + l]);
    double w2 = ws[n - 1] * ws[n - 1];
    t->aex = apx[n - 1] - w2 * (ex - px[n - 1]);
    t->aey = apy[n - 1] - w2 * (ey - py[n - 1]);
    double vx = 0.0, vy = 0.0;
    for (int j = 0; j < n; j++) {
        vx += t->jx[j] * dq[j];
        vy += t->jy[j] * dq[j];
    }
    t->vx = vx;
    t->vy = vy;
    t->w = ws[n - 1];
    double ce = cos(t->phi_e), se = sin(t->phi_e);
    t->sx = ce * gxp - se * gyp;
    t->sy = se * gxp + ce * gyp;
}

/* Solve a x = b in place (a: n x n row-major with stride lda, b: n x m with stride ldb) by
 * Gaussian elimination with partial pivoting; a and b are overwritten, x ends in b. */
static int solve(int n, double *a, int lda, double *b, int m, int ldb)
{
    double scale = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) scale = fmax(scale, fabs(a[i * lda + j]));
    if (scale == 0.0) scale = 1.0;
    for (int col = 0; col < n; col++) {
        int piv = col;
        for (int r = col + 1; r < n; r++)
            if (fabs(a[r * lda + col]) > fabs(a[piv * lda + col])) piv = r;
        if (!(fabs(a[piv * lda + col]) > 1e-14 * scale)) return 1;
        if (piv != col) {
            for (int j = 0; j < n; j++) {
                double tmp = a[col * lda + j];
                a[col * lda + j] = a[piv * lda + j];
                a[piv * lda + j] = tmp;
            }
            for (int j = 0; j < m; j++) {
                double tmp = b[col * ldb + j];
                b[col * ldb + j] = b[piv * ldb + j];
                b[piv * ldb + j] = tmp;
            }
        }
        double inv = 1.0 / a[col * lda + col];
        for (int r = col + 1; r < n; r++) {
            double f = a[r * lda + col] * inv;
            if (f != 0.0) {
                for (int j = col; j < n; j++) a[r * lda + j] -= f * a[col * lda + j];
                for (int j = 0; j < m; j++) b[r * ldb + j] -= f * b[col * ldb + j];
            }
        }
    }
    for (int r = n - 1; r >= 0; r--) {
        double inv = 1.0 / a[r * lda + r];
        for (int j = 0; j < m; j++) {
            double acc = b[r * ldb + j];
            for (int l = r + 1; l < n; l++) acc -= a[r * lda + l] * b[l * ldb + j];
            b[r * ldb + j] = acc * inv;
        }
    }
    return 0;
}

/* PlanarSample.forward_dynamics: ddq (N) and, if wrenches != NULL, the grasp wrenches (r x 3). */
static int forward_dynamics(const Consts *k, const double *q, const double *dq, const double *tau,
                            ArmTerms *t, int have_terms, double *ddq, double *wrenches)
{
    const int n = k->n, r = k->r, nc = 3 * (r - 1);
    for (int i = 0; i < n * r; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(tau[i]))) return NON_FINITE;
    if (!have_terms)
        for (int a = 0; a < r; a++) arm_terms(k, k->arm[a], q + a * n, dq + a * n, &t[a]);
    const ArmTerms *t0 = &t[0];
    /* object kinematics through arm 1: J_c, c1, omega */
    double jc0[MAXN], jc1[MAXN];
    const double *jc2 = t0->jw;
    for (int j = 0; j < n; j++) {
        jc0[j] = t0->jx[j] - t0->sy * jc2[j];
        jc1[j] = t0->jy[j] + t0->sx * jc2[j];
    }
    const double w = t0->w, w2 = w * w;
    const double c1x = t0->aex - w2 * t0->sx, c1y = t0->aey - w2 * t0->sy, c1z = 0.0;
    const double m = k->m_obj, izz = k->izz_obj;
    const double hc0 = -m * k->gx, hc1 = -m * k->gy;
    const double u0 = m * c1x + hc0, u1 = m * c1y + hc1, u2 = izz * c1z;
    /* per arm: [block | rhs | Lambda^T rows] solved in place */
    double blk[MAXR][MAXN][MAXN];
    double sol[MAXR][MAXN][1 + MAXC];
    double lt[MAXR][MAXN][MAXC];
    double gam[MAXC];
    for (int a = 0; a < r; a++) {
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < n; j++) blk[a][i][j] = t[a].m[i][j];
            double rhs = t[a].re[i] + tau[a * n + i];
            if (a == 0) {
                for (int j = 0; j < n; j++) blk[a][i][j] += m * (jc0[i] * jc0[j] + jc1[i] * jc1[j]) + izz * jc2[i] * jc2[j];
                rhs -= jc0[i] * u0 + jc1[i] * u1 + jc2[i] * u2;
            }
            sol[a][i][0] = rhs;
            for (int c = 0; c < nc; c++) lt[a][i][c] = 0.0;
        }
    }
    for (int a = 1; a < r; a++) {
        const ArmTerms *ta = &t[a];
        const int base = 3 * (a - 1);
        for (int i = 0; i < n; i++) {
            lt[0][i][base] = -(jc0[i] + ta->sy * jc2[i]);
            lt[0][i][base + 1] = -(jc1[i] - ta->sx * jc2[i]);
            lt[0][i][base + 2] = -jc2[i];
            lt[a][i][base] = ta->jx[i];
            lt[a][i][base + 1] = ta->jy[i];
            lt[a][i][base + 2] = ta->jw[i];
        }
        gam[base] = c1x + ta->sy * c1z + w2 * ta->sx - ta->aex;
        gam[base + 1] = c1y - ta->sx * c1z + w2 * ta->sy - ta->aey;
        gam[base + 2] = c1z;
    }
    for (int a = 0; a < r; a++) {
        for (int i = 0; i < n; i++)
            for (int c = 0; c < nc; c++) sol[a][i][1 + c] = lt[a][i][c];
        if (solve(n, &blk[a][0][0], MAXN, &sol[a][0][0], 1 + nc, 1 + MAXC)) return SINGULAR_BLOCK;
    }
    double f[MAXC];
    if (nc > 0) {
        double s_mat[MAXC][MAXC], s_rhs[MAXC][1];
        for (int c = 0; c < nc; c++) {
            s_rhs[c][0] = -gam[c];
            for (int d = 0; d < nc; d++) s_mat[c][d] = 0.0;
        }
        for (int a = 0; a < r; a++)
            for (int i = 0; i < n; i++) {
                const double xr = sol[a][i][0];
                for (int c = 0; c < nc; c++) {
                    const double la = lt[a][i][c];
                    if (la != 0.0) {
                        s_rhs[c][0] += la * xr;
                        for (int d = 0; d < nc; d++) s_mat[c][d] += la * sol[a][i][1 + d];
                    }
                }
            }
        if (solve(nc, &s_mat[0][0], MAXC, &s_rhs[0][0], 1, 1)) return SINGULAR_SCHUR;
        for (int c = 0; c < nc; c++) f[c] = s_rhs[c][0];
    }
    for (int a = 0; a < r; a++)
        for (int i = 0; i < n; i++) {
            double acc = sol[a][i][0];
            for (int c = 0; c < nc; c++) acc -= sol[a][i][1 + c] * f[c];
            ddq[a * n + i] = acc;
        }
    if (wrenches != NULL) {
        double acc0 = c1x, acc1 = c1y, acc2 = c1z;
        for (int j = 0; j < n; j++) {
            acc0 += jc0[j] * ddq[j];
            acc1 += jc1[j] * ddq[j];
            acc2 += jc2[j] * ddq[j];
        }
        double tot0 = m * acc0 + hc0, tot1 = m * acc1 + hc1, tot2 = izz * acc2;
        for (int a = 1; a < r; a++) {
            const double fx = f[3 * (a - 1)], fy = f[3 * (a - 1) + 1], fz = f[3 * (a - 1) + 2];
            wrenches[3 * a] = fx;
            wrenches[3 * a + 1] = fy;
            wrenches[3 * a + 2] = fz;
            tot0 -= fx;
            tot1 -= fy;
            tot2 -= t[a].sy * fx - t[a].sx * fy + fz;
        }
        wrenches[0] = tot0;
        wrenches[1] = tot1;
        wrenches[2] = -t0->sy * tot0 + t0->sx * tot1 + tot2;
    }
    return OK;
}

/* loop_violation_planar */
static double loop_violation(const Consts *k, const ArmTerms *t)
{
    double worst = 0.0, ref[6] = {0};
    for (int a = 0; a < k->r; a++) {
        const ArmTerms *ta = &t[a];
        const double grasp_yaw = k->arm[a][8];
        const double pose[3] = {ta->ex + ta->sx, ta->ey + ta->sy, ta->phi_e + grasp_yaw};
        const double vel[3] = {ta->vx - ta->sy * ta->w, ta->vy + ta->sx * ta->w, ta->w};
        if (a == 0) {
            memcpy(ref, pose, sizeof pose);
            memcpy(ref + 3, vel, sizeof vel);
            continue;
        }
        const double dphi = pose[2] - ref[2];
        const double cand[7] = {fabs(pose[0] - ref[0]), fabs(pose[1] - ref[1]), fabs(sin(dphi)), 1.0 - cos(dphi),
                                fabs(vel[0] - ref[3]), fabs(vel[1] - ref[4]), fabs(vel[2] - ref[5])};
        for (int i = 0; i < 7; i++) worst = fmax(worst, cand[i]);
    }
    return worst;
}

/* One classical RK4 step with tau held (Integrator.step), then the new state's loop violation. */
static int rk4_step(const Consts *k, const double *q, const double *dq, const double *tau, double h,
                    double *q_out, double *dq_out, double *violation)
{
    const int N = k->n * k->r;
    ArmTerms t[MAXR];
    double k1[MAXN * MAXR], k2[MAXN * MAXR], k3[MAXN * MAXR], k4[MAXN * MAXR];
    double q2[MAXN * MAXR], v2[MAXN * MAXR], q3[MAXN * MAXR], v3[MAXN * MAXR], q4[MAXN * MAXR], v4[MAXN * MAXR];
    int rc;
    if ((rc = forward_dynamics(k, q, dq, tau, t, 0, k1, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q2[i] = q[i] + 0.5 * h * dq[i];
        v2[i] = dq[i] + 0.5 * h * k1[i];
    }
    if ((rc = forward_dynamics(k, q2, v2, tau, t, 0, k2, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q3[i] = q[i] + 0.5 * h * v2[i];
        v3[i] = dq[i] + 0.5 * h * k2[i];
    }
    if ((rc = forward_dynamics(k, q3, v3, tau, t, 0, k3, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q4[i] = q[i] + h * v3[i];
        v4[i] = dq[i] + h * k3[i];
    }
    if ((rc = forward_dynamics(k, q4, v4, tau, t, 0, k4, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q_out[i] = q[i] + h / 6.0 * (dq[i] + 2 * v2[i] + 2 * v3[i] + v4[i]);
        dq_out[i] = dq[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
        if (!(isfinite(q_out[i]) && isfinite(dq_out[i]))) return NON_FINITE;
    }
    for (int a = 0; a < k->r; a++) arm_terms(k, k->arm[a], q_out + a * k->n, dq_out + a * k->n, &t[a]);
    *violation = loop_violation(k, t);
    return OK;
}

/* ------------------------------------------------------------------ control step (id_node) */

/* 2-norm condition number of a 3 x 3 matrix (rows jx, jy, jw) by one-sided Jacobi SVD: the
 * columns are rotated until orthogonal; the singular values are then their norms. */
static double cond3(const double *jx, const double *jy, const double *jw)
{
    double a[3][3];
    for (int j = 0; j < 3; j++) {
        a[0][j] = jx[j];
        a[1][j] = jy[j];
        a[2][j] = jw[j];
    }
    for (int sweep = 0; sweep < 30; sweep++) {
        int rotated = 0;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                double alpha = 0.0, beta = 0.0, gamma = 0.0;
                for (int i = 0; i < 3; i++) {
                    alpha += a[i][p] * a[i][p];
                    beta += a[i][q] * a[i][q];
                    gamma += a[i][p] * a[i][q];
                }
                if (gamma == 0.0 || fabs(gamma) <= 1e-17 * sqrt(alpha * beta)) continue;
                rotated = 1;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), sn = c * t;
                for (int i = 0; i < 3; i++) {
                    double x = a[i][p], y = a[i][q];
                    a[i][p] = c * x - sn * y;
                    a[i][q] = sn * x + c * y;
                }
            }
        if (!rotated) break;
    }
    double smax = 0.0, smin = INFINITY;
    for (int j = 0; j < 3; j++) {
        double nrm = sqrt(a[0][j] * a[0][j] + a[1][j] * a[1][j] + a[2][j] * a[2][j]);
        smax = fmax(smax, nrm);
        smin = fmin(smin, nrm);
    }
    return smin > 0.0 ? smax / smin : INFINITY;
}

enum { ZERO_INTERNAL = 0, OPTIMAL = 1 };
enum { SINGULAR_JACOBIAN = 5, SINGULAR_GQG = 6, UNSUPPORTED = 7 };

/* Zero-internal-force inverse dynamics of one sample (eqs. 28-30, the equal-share W^+):
 * tau (N), grasp wrenches (r x 3), object wrench Y (3) and object acceleration (3). */
static void zero_internal_id(const Consts *k, const ArmTerms *t, const double *ddq, double *tau, double forces[][3],
                             double *y, double *acc_obj)
{
    const int n = k->n, r = k->r;
    const ArmTerms *t0 = &t[0];
    const double w2 = t0->w * t0->w;
    double jc0[MAXN], jc1[MAXN];
    const double *jc2 = t0->jw;
    for (int j = 0; j < n; j++) {
        jc0[j] = t0->jx[j] - t0->sy * jc2[j];
        jc1[j] = t0->jy[j] + t0->sx * jc2[j];
    }
    double ao0 = t0->aex - w2 * t0->sx, ao1 = t0->aey - w2 * t0->sy, ao2 = 0.0;
    for (int j = 0; j < n; j++) {
        ao0 += jc0[j] * ddq[j];
        ao1 += jc1[j] * ddq[j];
        ao2 += jc2[j] * ddq[j];
    }
    const double m = k->m_obj, izz = k->izz_obj, inv_r = 1.0 / r;
    const double y0 = m * (ao0 - k->gx), y1 = m * (ao1 - k->gy), y2 = izz * ao2;
    for (int a = 0; a < r; a++) {
        const ArmTerms *ta = &t[a];
        forces[a][0] = inv_r * y0;
        forces[a][1] = inv_r * y1;
        forces[a][2] = inv_r * (-ta->sy * y0 + ta->sx * y1 + y2);
        for (int i = 0; i < n; i++) {
            double acc_i = 0.0;
            for (int j = 0; j < n; j++) acc_i += ta->m[i][j] * ddq[a * n + j];
            tau[a * n + i] = acc_i - ta->re[i] + ta->jx[i] * forces[a][0] + ta->jy[i] * forces[a][1]
                             + ta->jw[i] * forces[a][2];
        }
    }
    y[0] = y0;
    y[1] = y1;
    y[2] = y2;
    acc_obj[0] = ao0;
    acc_obj[1] = ao1;
    acc_obj[2] = ao2;
}

/* G = J^T V (N x 3(r-1)), the joint torques of a unit internal wrench (eq. 31): arm 0's rows
 * -J_0^T W_0^-1 in every block, arm k's rows J_k^T W_k^-1 in block k (W^-1 = [[1,0,0],[0,1,0],[-sy,sx,1]]). */
static void internal_wrench_map(const Consts *k, const ArmTerms *t, double g[][MAXC])
{
    const int n = k->n, r = k->r, N = n * r, nc = 3 * (r - 1);
    const ArmTerms *t0 = &t[0];
    for (int i = 0; i < N; i++)
        for (int c = 0; c < nc; c++) g[i][c] = 0.0;
    for (int a = 1; a < r; a++) {
        const int base = 3 * (a - 1);
        const ArmTerms *ta = &t[a];
        for (int i = 0; i < n; i++) {
            const double j0[3] = {t0->jx[i] - t0->sy * t0->jw[i], t0->jy[i] + t0->sx * t0->jw[i], t0->jw[i]};
            const double jk[3] = {ta->jx[i] - ta->sy * ta->jw[i], ta->jy[i] + ta->sx * ta->jw[i], ta->jw[i]};
            for (int c = 0; c < 3; c++) {
                g[i][base + c] = -j0[c];
                g[a * n + i][base + c] = jk[c];
            }
        }
    }
}

/* Offsets into the output buffer of control_step (N joints, r arms). */
typedef struct { int tau, forces, internal, y, acc_obj, ddq, acc, err, pos, vel, yaw, cond, size; } Layout;

static Layout layout(int N, int r)
{
    Layout L;
    L.tau = 0;
    L.forces = L.tau + N;
    L.internal = L.forces + 3 * r;
    L.y = L.internal + 3 * (r - 1);
    L.acc_obj = L.y + 3;
    L.ddq = L.acc_obj + 3;
    L.acc = L.ddq + N;
    L.err = L.acc + 6;
    L.pos = L.err + 6;
    L.vel = L.pos + 2;
    L.yaw = L.vel + 6;
    L.cond = L.yaw + 1;
    L.size = L.cond + 2;  /* condition number, index of the worst arm */
    return L;
}

/* Controller._step_planar: object state through arm 1, PD + feed-forward object acceleration,
 * joint accelerations of every arm (eqs. 16, 24), inverse dynamics by zero_internal (eq. 30)
 * or optimal (eqs. 31-35), internal wrench (eq. 8). Three-joint arms only (J square).
 * inp = [ref_x, ref_y, ref_z, ref_yaw, object_z, max_condition, ref_vel[6], ref_acc[6]]. */
static int control_step(const Consts *k, const double *q, const double *dq, const double *inp, const double *kp,
                        const double *kd, int method, const double *wq, double *out)
{
    const int n = k->n, r = k->r, N = n * r, nc = 3 * (r - 1);
    if (n != 3) return UNSUPPORTED;
    const Layout L = layout(N, r);
    for (int i = 0; i < N; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]))) return NON_FINITE;
    ArmTerms t[MAXR];
    for (int a = 0; a < r; a++) arm_terms(k, k->arm[a], q + a * n, dq + a * n, &t[a]);
    const ArmTerms *t0 = &t[0];
    /* object state (eq. 13) */
    const double w = t0->w;
    const double px = t0->ex + t0->sx, py = t0->ey + t0->sy, yaw = t0->phi_e + k->arm[0][8];
    const double vel[6] = {t0->vx - t0->sy * w, t0->vy + t0->sx * w, 0.0, 0.0, 0.0, w};
    const double dyaw = atan2(sin(inp[3] - yaw), cos(inp[3] - yaw));
    const double err[6] = {inp[0] - px, inp[1] - py, inp[2] - inp[4], 0.0, 0.0, dyaw};
    double acc[6];
    for (int i = 0; i < 6; i++) acc[i] = inp[12 + i] + kd[i] * (inp[6 + i] - vel[i]) + kp[i] * err[i];
    /* Jacobian conditions */
    double worst = 0.0;
    int worst_arm = 0;
    for (int a = 0; a < r; a++) {
        double c = cond3(t[a].jx, t[a].jy, t[a].jw);
        if (!(c <= worst)) {
            worst = c;
            worst_arm = a;
        }
        if (!(c < inp[5])) {
            out[L.cond] = c;
            out[L.cond + 1] = a;
            return SINGULAR_JACOBIAN;
        }
    }
    /* joint accelerations: J_k ddq_k = W_k^T a - beta_k - Jdot_k dq_k (planar rows x, y, yaw) */
    double ddq[MAXN * MAXR];
    const double w2 = w * w, a0 = acc[0], a1 = acc[1], a2 = acc[5];
    for (int a = 0; a < r; a++) {
        const ArmTerms *ta = &t[a];
        double jm[3][3], rhs[3][1];
        for (int j = 0; j < 3; j++) {
            jm[0][j] = ta->jx[j];
            jm[1][j] = ta->jy[j];
            jm[2][j] = ta->jw[j];
        }
        rhs[0][0] = a0 + ta->sy * a2 + w2 * ta->sx - ta->aex;
        rhs[1][0] = a1 - ta->sx * a2 + w2 * ta->sy - ta->aey;
        rhs[2][0] = a2;
        if (solve(3, &jm[0][0], 3, &rhs[0][0], 1, 1)) {
            out[L.cond] = INFINITY;
            out[L.cond + 1] = a;
            return SINGULAR_JACOBIAN;
        }
        for (int j = 0; j < 3; j++) ddq[a * 3 + j] = rhs[j][0];
    }
    /* inverse dynamics (PlanarSample.inverse_dynamics) */
    double tau[MAXN * MAXR], forces[MAXR][3], yw[3], ao[3];
    zero_internal_id(k, t, ddq, tau, forces, yw, ao);
    const double y0 = yw[0], y1 = yw[1], y2 = yw[2], ao0 = ao[0], ao1 = ao[1], ao2 = ao[2];
    if (method == OPTIMAL && nc > 0) {
        double g[MAXN * MAXR][MAXC];
        internal_wrench_map(k, t, g);
        double gqg[MAXC][MAXC], gqt[MAXC][1];
        for (int c = 0; c < nc; c++) {
            double acc_t = 0.0;
            for (int i = 0; i < N; i++) acc_t += g[i][c] * wq[i] * tau[i];
            gqt[c][0] = -acc_t;
            for (int d = 0; d < nc; d++) {
                double acc_g = 0.0;
                for (int i = 0; i < N; i++) acc_g += g[i][c] * wq[i] * g[i][d];
                gqg[c][d] = acc_g;
            }
        }
        if (solve(nc, &gqg[0][0], MAXC, &gqt[0][0], 1, 1)) return SINGULAR_GQG;
        for (int i = 0; i < N; i++) {
            double acc_z = 0.0;
            for (int c = 0; c < nc; c++) acc_z += g[i][c] * gqt[c][0];
            tau[i] += acc_z;
        }
        for (int a = 1; a < r; a++) {
            const double *z = &gqt[3 * (a - 1)][0];
            const double z0 = z[0], z1 = gqt[3 * (a - 1) + 1][0], z2 = gqt[3 * (a - 1) + 2][0];
            const int who[2] = {0, a};
            const double sign[2] = {-1.0, 1.0};
            for (int h = 0; h < 2; h++) {
                const ArmTerms *tk = &t[who[h]];
                forces[who[h]][0] += sign[h] * z0;
                forces[who[h]][1] += sign[h] * z1;
                forces[who[h]][2] += sign[h] * (-tk->sy * z0 + tk->sx * z1 + z2);
            }
        }
    }
    /* internal wrench (eq. 8): W_k F_k - mean */
    double wf[MAXR][3], fc[3] = {0.0, 0.0, 0.0};
    for (int a = 0; a < r; a++) {
        wf[a][0] = forces[a][0];
        wf[a][1] = forces[a][1];
        wf[a][2] = t[a].sy * forces[a][0] - t[a].sx * forces[a][1] + forces[a][2];
        for (int c = 0; c < 3; c++) fc[c] += wf[a][c] / r;
    }
    for (int i = 0; i < N; i++) {
        out[L.tau + i] = tau[i];
        out[L.ddq + i] = ddq[i];
    }
    for (int a = 0; a < r; a++)
        for (int c = 0; c < 3; c++) out[L.forces + 3 * a + c] = forces[a][c];
    for (int a = 1; a < r; a++)
        for (int c = 0; c < 3; c++) out[L.internal + 3 * (a - 1) + c] = wf[a][c] - fc[c];
    out[L.y] = y0;
    out[L.y + 1] = y1;
    out[L.y + 2] = y2;
    out[L.acc_obj] = ao0;
    out[L.acc_obj + 1] = ao1;
    out[L.acc_obj + 2] = ao2;
    for (int i = 0; i < 6; i++) {
        out[L.acc + i] = acc[i];
        out[L.err + i] = err[i];
        out[L.vel + i] = vel[i];
    }
    out[L.pos] = px;
    out[L.pos + 1] = py;
    out[L.yaw] = yaw;
    out[L.cond] = worst;
    out[L.cond + 1] = worst_arm;
    return OK;
}

/* ------------------------------------------------------------------ Python glue */

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static int get_buffer(PyObject *obj, Buf *b, Py_ssize_t want, int writable, const char *what)
{
    b->held = 0;
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || b->view.format == NULL || strcmp(b->view.format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous float64 buffer", what);
        return -1;
    }
    if (want >= 0 && b->view.len / 8 != want) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, want, b->view.len / 8);
        return -1;
    }
    return 0;
}

static void release(Buf *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].held) PyBuffer_Release(&bufs[i].view);
}

static PyObject *status_error(int rc)
{
    switch (rc) {
    case SINGULAR_BLOCK: PyErr_SetString(PyExc_ArithmeticError, "singular:I~ (merged inertia)"); break;
    case SINGULAR_SCHUR: PyErr_SetString(PyExc_ArithmeticError, "singular:Lambda I~^-1 Lambda^T (grasp constraint)"); break;
    case NON_FINITE: PyErr_SetString(PyExc_ArithmeticError, "non-finite:state"); break;
    default: PyErr_SetString(PyExc_ValueError, "constants: bad sizes"); break;
    }
    return NULL;
}

/* The common start of the functions below: the argument count, then the constants (args[0]).
 * Clears the ``nbuf`` buffers first, so ``release(b, nbuf)`` is always safe. */
static int open_call(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, const char *usage, Buf *b, int nbuf,
                     Consts *k)
{
    memset(b, 0, sizeof(Buf) * (size_t)nbuf);
    if (nargs != want) {
        PyErr_SetString(PyExc_TypeError, usage);
        return -1;
    }
    if (get_buffer(args[0], &b[0], -1, 0, "consts") < 0) return -1;
    if (unpack((const double *)b[0].view.buf, b[0].view.len / 8, k)) {
        status_error(BAD_SIZES);
        return -1;
    }
    return 0;
}

/* forward_dynamics(consts, q, dq, tau, ddq_out, wrenches_out) -> None */
static PyObject *py_forward_dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[6];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 6, "forward_dynamics(consts, q, dq, tau, ddq_out, wrenches_out)", b, 6, &k) < 0) goto done;
    {
        const Py_ssize_t N = (Py_ssize_t)k.n * k.r;
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0
            || get_buffer(args[3], &b[3], N, 0, "tau") < 0 || get_buffer(args[4], &b[4], N, 1, "ddq_out") < 0
            || get_buffer(args[5], &b[5], 3 * (Py_ssize_t)k.r, 1, "wrenches_out") < 0)
            goto done;
        ArmTerms t[MAXR];
        int rc = forward_dynamics(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, t, 0, b[4].view.buf, b[5].view.buf);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 6);
    return result;
}

/* rk4_step(consts, q, dq, tau, h, q_out, dq_out) -> loop violation of the new state (float) */
static PyObject *py_rk4_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[6];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 7, "rk4_step(consts, q, dq, tau, h, q_out, dq_out)", b, 6, &k) < 0) goto done;
    double h = PyFloat_AsDouble(args[4]);
    if (h == -1.0 && PyErr_Occurred()) goto done;
    {
        const Py_ssize_t N = (Py_ssize_t)k.n * k.r;
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0
            || get_buffer(args[3], &b[3], N, 0, "tau") < 0 || get_buffer(args[5], &b[4], N, 1, "q_out") < 0
            || get_buffer(args[6], &b[5], N, 1, "dq_out") < 0)
            goto done;
        double violation = 0.0;
        int rc = rk4_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, h, b[4].view.buf, b[5].view.buf, &violation);
        if (rc) { status_error(rc); goto done; }
        result = PyFloat_FromDouble(violation);
    }
done:
    release(b, 6);
    return result;
}

/* loop_violation(consts, q, dq) -> float */
static PyObject *py_loop_violation(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[3];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 3, "loop_violation(consts, q, dq)", b, 3, &k) < 0) goto done;
    {
        const Py_ssize_t N = (Py_ssize_t)k.n * k.r;
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0) goto done;
        ArmTerms t[MAXR];
        const double *q = b[1].view.buf, *dq = b[2].view.buf;
        for (int a = 0; a < k.r; a++) arm_terms(&k, k.arm[a], q + a * k.n, dq + a * k.n, &t[a]);
        result = PyFloat_FromDouble(loop_violation(&k, t));
    }
done:
    release(b, 3);
    return result;
}

/* object_state(consts, q, dq, out) -> None: out = (x, y, yaw, vx, vy, wz) of the object's frame C
 * through arm 1 (p_C = p_e + R_e s, yaw_C = yaw_e + grasp yaw, v_C = v_e + w x s_1), world frame. */
static PyObject *py_object_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 4, "object_state(consts, q, dq, out)", b, 4, &k) < 0) goto done;
    {
        const Py_ssize_t N = (Py_ssize_t)k.n * k.r;
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0
            || get_buffer(args[3], &b[3], 6, 1, "out") < 0)
            goto done;
        ArmTerms t;
        arm_terms(&k, k.arm[0], b[1].view.buf, b[2].view.buf, &t);
        double *out = b[3].view.buf;
        out[0] = t.ex + t.sx;
        out[1] = t.ey + t.sy;
        out[2] = t.phi_e + k.arm[0][8];
        out[3] = t.vx - t.sy * t.w;
        out[4] = t.vy + t.sx * t.w;
        out[5] = t.w;
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 4);
    return result;
}

/* id_parts(consts, q, dq, ddq, out) -> None: out = [tau0 (N), grasp wrenches (3r), G (N x nc, row-major),
 * V (3r x nc, row-major), Y (3), object acceleration (3)]: the zero-internal torques and what a unit
 * internal wrench adds to the torques (G) and to the grasp wrenches (V); nc = 3 (r - 1). */
static PyObject *py_id_parts(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[5];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 5, "id_parts(consts, q, dq, ddq, out)", b, 5, &k) < 0) goto done;
    {
        const int n = k.n, r = k.r, N = n * r, nc = 3 * (r - 1);
        const Py_ssize_t size = N + 3 * r + N * nc + 3 * r * nc + 6;
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0
            || get_buffer(args[3], &b[3], N, 0, "ddq") < 0 || get_buffer(args[4], &b[4], size, 1, "out") < 0)
            goto done;
        const double *q = b[1].view.buf, *dq = b[2].view.buf, *ddq = b[3].view.buf;
        for (int i = 0; i < N; i++)
            if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(ddq[i]))) { status_error(NON_FINITE); goto done; }
        ArmTerms t[MAXR];
        for (int a = 0; a < r; a++) arm_terms(&k, k.arm[a], q + a * n, dq + a * n, &t[a]);
        double *out = b[4].view.buf;
        double forces[MAXR][3], g[MAXN * MAXR][MAXC];
        zero_internal_id(&k, t, ddq, out, forces, out + N + 3 * r + N * nc + 3 * r * nc,
                         out + N + 3 * r + N * nc + 3 * r * nc + 3);
        for (int a = 0; a < r; a++)
            for (int c = 0; c < 3; c++) out[N + 3 * a + c] = forces[a][c];
        internal_wrench_map(&k, t, g);
        double *gout = out + N + 3 * r, *vout = gout + N * nc;
        for (int i = 0; i < N; i++)
            for (int c = 0; c < nc; c++) gout[i * nc + c] = g[i][c];
        for (int i = 0; i < 3 * r * nc; i++) vout[i] = 0.0;
        for (int a = 1; a < r; a++) {
            const int base = 3 * (a - 1);
            const int who[2] = {0, a};
            const double sign[2] = {-1.0, 1.0};
            for (int h = 0; h < 2; h++) {  /* +-W^-1 of arm who[h] in block a */
                const ArmTerms *tk = &t[who[h]];
                double *rows = vout + 3 * who[h] * nc;
                rows[0 * nc + base + 0] = sign[h];
                rows[1 * nc + base + 1] = sign[h];
                rows[2 * nc + base + 0] = -sign[h] * tk->sy;
                rows[2 * nc + base + 1] = sign[h] * tk->sx;
                rows[2 * nc + base + 2] = sign[h];
            }
        }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 5);
    return result;
}

/* control_step(consts, q, dq, inp, kp, kd, method, weights, out) -> status (0 ok, 5 singular J,
 * 6 singular G^T Q G, 7 unsupported: not three joints per arm); out as layout() */
static PyObject *py_control_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Consts k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 9, "control_step(consts, q, dq, inp, kp, kd, method, weights, out)", b, 8, &k) < 0) goto done;
    long method = PyLong_AsLong(args[6]);
    if (method == -1 && PyErr_Occurred()) goto done;
    {
        const Py_ssize_t N = (Py_ssize_t)k.n * k.r;
        const Layout L = layout((int)N, k.r);
        if (get_buffer(args[1], &b[1], N, 0, "q") < 0 || get_buffer(args[2], &b[2], N, 0, "dq") < 0
            || get_buffer(args[3], &b[3], 18, 0, "inp") < 0 || get_buffer(args[4], &b[4], 6, 0, "kp") < 0
            || get_buffer(args[5], &b[5], 6, 0, "kd") < 0 || get_buffer(args[7], &b[6], N, 0, "weights") < 0
            || get_buffer(args[8], &b[7], L.size, 1, "out") < 0)
            goto done;
        int rc = control_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, b[5].view.buf,
                              (int)method, b[6].view.buf, b[7].view.buf);
        if (rc == NON_FINITE) { status_error(rc); goto done; }
        result = PyLong_FromLong(rc);
    }
done:
    release(b, 8);
    return result;
}

/* control_layout(N, r) -> dict of offsets into control_step's output */
static PyObject *py_control_layout(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "control_layout(N, r)");
        return NULL;
    }
    long N = PyLong_AsLong(args[0]), r = PyLong_AsLong(args[1]);
    if (PyErr_Occurred()) return NULL;
    Layout L = layout((int)N, (int)r);
    return Py_BuildValue("{si,si,si,si,si,si,si,si,si,si,si,si,si}", "tau", L.tau, "forces", L.forces,
                         "internal", L.internal, "y", L.y, "acc_obj", L.acc_obj, "ddq", L.ddq, "acc", L.acc,
                         "err", L.err, "pos", L.pos, "vel", L.vel, "yaw", L.yaw, "cond", L.cond, "size", L.size);
}

/* cond3(jacobian (3 x 3)) -> 2-norm condition number */
static PyObject *py_cond3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 1) {
        PyErr_SetString(PyExc_TypeError, "cond3(matrix)");
        return NULL;
    }
    Buf b[1];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (get_buffer(args[0], &b[0], 9, 0, "matrix") == 0) {
        const double *a = b[0].view.buf;
        result = PyFloat_FromDouble(cond3(a, a + 3, a + 6));
    }
    release(b, 1);
    return result;
}

static PyMethodDef methods[] = {
    {"control_step", (PyCFunction)(void (*)(void))py_control_step, METH_FASTCALL,
     "control_step(consts, q, dq, inp, kp, kd, method, weights, out) -> status"},
    {"id_parts", (PyCFunction)(void (*)(void))py_id_parts, METH_FASTCALL,
     "id_parts(consts, q, dq, ddq, out): zero-internal torques, grasp wrenches, G, V, Y, object acceleration"},
    {"control_layout", (PyCFunction)(void (*)(void))py_control_layout, METH_FASTCALL,
     "control_layout(N, r) -> offsets into control_step's output"},
    {"cond3", (PyCFunction)(void (*)(void))py_cond3, METH_FASTCALL, "cond3(matrix) -> 2-norm condition number"},
    {"object_state", (PyCFunction)(void (*)(void))py_object_state, METH_FASTCALL,
     "object_state(consts, q, dq, out): the object's planar pose and world twist through arm 1"},
    {"forward_dynamics", (PyCFunction)(void (*)(void))py_forward_dynamics, METH_FASTCALL,
     "forward_dynamics(consts, q, dq, tau, ddq_out, wrenches_out): closed-chain forward dynamics of one sample"},
    {"rk4_step", (PyCFunction)(void (*)(void))py_rk4_step, METH_FASTCALL,
     "rk4_step(consts, q, dq, tau, h, q_out, dq_out) -> loop violation of the new state"},
    {"loop_violation", (PyCFunction)(void (*)(void))py_loop_violation, METH_FASTCALL,
     "loop_violation(consts, q, dq) -> largest disagreement of the arms on the object's pose and twist"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_planar_kernel",
    "Compiled RK4 step and forward dynamics of planar closed chains (see coop_dynamics.compiled_kernel).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__planar_kernel(void) { return PyModule_Create(&module); }
