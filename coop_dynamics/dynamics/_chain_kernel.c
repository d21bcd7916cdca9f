/*
 * The compiled closed-chain kernel: the per-sample work of every system the config language
 * describes (r >= 2 arms of any number of revolute joints, planar or spatial, YAML or URDF).
 *
 * The same equations as the numpy reference (coop_dynamics/gibbs_appell.py, kinematics.py,
 * object_dynamics.py, closed_chain.py, distribution.py, control.py), written out over C arrays
 * for one sample at a time; the batch entry points loop over samples here, not in Python:
 *
 *   - each arm by the recursive Gibbs-Appell formulation (paper eqs. 9-10): forward kinematics,
 *     the recursive link accelerations at ddq = 0 (angular velocity/acceleration, origin and COM
 *     accelerations, gravity as an upward base acceleration), the gradient of the Gibbs function
 *     S at ddq = 0 accumulated tip to base (-Re_m, O(n)), and its Hessian I_m = d^2 S / dddq^2
 *     accumulated with composite bodies (O(n^2)), which the forward dynamics needs; the inverse
 *     dynamics and the control step take the gradient at the actual ddq instead (arm_torques:
 *     I_m ddq - Re_m in O(n), without I_m); the end-effector Jacobian and J-dot q-dot;
 *   - the object's Newton-Euler terms (eqs. 11-13) and the grasp matrices W_m, W_m^-1 (eqs. 1-8),
 *     every 6-D quantity reduced to the system's task rows (planar: x, y, theta_z = rows 0, 1, 5,
 *     which is how a planar system is the special case, not a separate implementation);
 *   - the closed-chain forward dynamics (eqs. 20-27: the object merged into arm 1, the grasp
 *     constraints Lambda ddq = gamma solved by the Schur complement of the block-diagonal merged
 *     inertia) and the classical RK4 step with the torques held;
 *   - the inverse dynamics of every distribution (eqs. 28-35): zero_internal, optimal (null-space
 *     form), zero_internal_inertial, and bounded: the least-distance QP of coop_dynamics/bounded.py
 *     (min 1/2 tau^T Q tau within the motor envelopes and an internal-wrench box, Lawson-Hanson NNLS);
 *   - id_node's computed-torque control step (object state, pose error with the rotation log,
 *     task-space PD, joint accelerations through the grasp kinematics, Jacobian condition numbers
 *     by a one-sided Jacobi SVD, then the distribution).
 *
 * Model/data split (as Pinocchio's): the constants of a system are one read-only flat buffer
 * (packed once by coop_dynamics/kernel.py, layout below); the payload (object mass and inertia)
 * is a separate small buffer owned by the caller's workspace; every scratch array lives on the
 * C stack of the call (control_step's optional warm-start buffer is the caller's). No global state,
 * so calls from several threads never interfere; batch calls release the GIL.
 *
 * Constants: [r, d, rows[6], gravity[3],
 *             then per arm: n, base_p[3], base_R[9], tool_p[3], tool_R[9], grasp_p[3], grasp_R[9],
 *                           then per link: origin_p[3], origin_R[9], axis[3], mass, com[3], inertia[9],
 *                                          stall torque, no-load speed]
 * Payload:   [object mass, object inertia about C in the object frame [9]] per payload.
 * Matrices are row-major. No numpy headers: every array is a C-contiguous float64 buffer.
 * test/test_kernel.py holds every output equal to the numpy reference (1e-12).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define MAXN 16              /* joints per arm */
#define MAXR 8               /* arms */
#define MAXJ (MAXN * MAXR)   /* joints in all */
#define MAXC (6 * (MAXR - 1)) /* internal-wrench coordinates */
#define HEADER 11
#define ARM_HEAD 37
#define LINK 30
#define PAYLOAD 10
#define WARM_SVD 37         /* per arm in control_step's warm state: [k, V (k x k, k <= 6)] */
#define RELEASE_GIL_FROM 16  /* samples x payloads of a call from which it lets the GIL go */

enum { OK = 0, SINGULAR_BLOCK = 1, SINGULAR_SCHUR = 2, BAD_SIZES = 3, NON_FINITE = 4, SINGULAR_JACOBIAN = 5,
       SINGULAR_GQG = 6, SINGULAR_INERTIAL = 7 };
enum { ZERO_INTERNAL = 0, OPTIMAL = 1, ZERO_INTERNAL_INERTIAL = 2, PARTS = 3, BOUNDED = 4 };

typedef struct {
    int r, d, N;
    int rows[6];
    double g[3];
    int n[MAXR], off[MAXR];  /* joints, first joint's index */
    const double *arm[MAXR];
} Model;

typedef struct {
    int n;
    double R[MAXN][9], p[MAXN][3], z[MAXN][3], c[MAXN][3], Iw[MAXN][9];
    double pe[3], Re[9];
    double J[6][MAXN];        /* end-effector Jacobian, 6-D */
    double M[MAXN][MAXN];     /* I_m */
    double re[MAXN];          /* Re_m */
    double jdq[6], ve[6];     /* J-dot q-dot, end-effector twist */
    double w[MAXN][3], al[MAXN][3], ac[MAXN][3];  /* link angular velocity, and at ddq = 0 angular and COM acceleration */
} Arm;

typedef struct {
    Arm arm[MAXR];
    double s[MAXR][3];
    double W[MAXR][6][6], Wi[MAXR][6][6];  /* reduced W_m, W_m^-1 (d x d) */
    double Jr[MAXR][6][MAXN];              /* reduced J_m */
    double jdq[MAXR][6], beta[MAXR][6];    /* reduced J-dot q-dot, lever term */
    double Rc[9], omega[3], Kw[9];         /* object rotation, angular velocity, world inertia */
    double Mc[6][6], hc[6];                /* reduced diag(m I, K_c), [-m g; w x K w] */
    double Jc[6][MAXN], c1[6];             /* J_c = W_1^-T J_1, c_1 */
} Chain;

/* ------------------------------------------------------------------ small helpers */

static inline void cross3(const double *a, const double *b, double *o)
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    o[0] = x; o[1] = y; o[2] = z;
}

static inline double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline void mv3(const double *m, const double *v, double *o)
{
    double x = m[0] * v[0] + m[1] * v[1] + m[2] * v[2];
    double y = m[3] * v[0] + m[4] * v[1] + m[5] * v[2];
    double z = m[6] * v[0] + m[7] * v[1] + m[8] * v[2];
    o[0] = x; o[1] = y; o[2] = z;
}

static inline void mm3(const double *a, const double *b, double *o)
{
    double t[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) t[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(o, t, sizeof t);
}

/* o = a b a^T */
static void congruence3(const double *a, const double *b, double *o)
{
    double t[9];
    mm3(a, b, t);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) o[3 * i + j] = t[3 * i] * a[3 * j] + t[3 * i + 1] * a[3 * j + 1] + t[3 * i + 2] * a[3 * j + 2];
}

/* Rodrigues: I + sin(q) K + (1 - cos(q)) K^2 for the unit axis k (the reference's axis_angle_matrix) */
static void axis_angle(const double *k, double q, double *o)
{
    const double s = sin(q), c1 = 1.0 - cos(q);
    const double x = k[0], y = k[1], z = k[2];
    /* K^2 = k k^T - |k|^2 I, written out (|k| = 1 up to rounding: kept as the reference computes it) */
    const double xx = -(y * y + z * z), yy = -(x * x + z * z), zz = -(x * x + y * y);
    o[0] = 1.0 + c1 * xx; o[1] = -s * z + c1 * x * y; o[2] = s * y + c1 * x * z;
    o[3] = s * z + c1 * x * y; o[4] = 1.0 + c1 * yy; o[5] = -s * x + c1 * y * z;
    o[6] = -s * y + c1 * x * z; o[7] = s * x + c1 * y * z; o[8] = 1.0 + c1 * zz;
}

/* o = rf Rot(axis, q): two columns mixed when the axis is a coordinate axis (+-x, +-y, +-z: every
 * joint of the configs here), else the full product with Rodrigues' matrix (scratch rq) */
static void rotate_about_axis(const double *rf, const double *axis, double q, double *o, double *rq)
{
    int k = -1;
    double sign = 1.0;
    for (int x = 0; x < 3; x++) {
        const double a = axis[x], b = axis[(x + 1) % 3], c = axis[(x + 2) % 3];
        if ((a == 1.0 || a == -1.0) && b == 0.0 && c == 0.0) { k = x; sign = a; }
    }
    if (k < 0) {
        axis_angle(axis, q, rq);
        mm3(rf, rq, o);
        return;
    }
    const double s = sign * sin(q), c = cos(q);
    const int u = (k + 1) % 3, v = (k + 2) % 3;  /* Rot about e_k: column u' = c u + s v, v' = -s u + c v */
    for (int r = 0; r < 3; r++) {
        const double fu = rf[3 * r + u], fv = rf[3 * r + v];
        o[3 * r + k] = rf[3 * r + k];
        o[3 * r + u] = c * fu + s * fv;
        o[3 * r + v] = -s * fu + c * fv;
    }
}

/* Cholesky a = L L^T in place (lower triangle, row-major, leading dimension lda); 0 when positive definite */
static int cholesky(int n, double *a, int lda)
{
    for (int j = 0; j < n; j++) {
        double d = a[j * lda + j];
        for (int k = 0; k < j; k++) d -= a[j * lda + k] * a[j * lda + k];
        if (!(d > 0.0) || !isfinite(d)) return -1;
        d = sqrt(d);
        a[j * lda + j] = d;
        for (int i = j + 1; i < n; i++) {
            double v = a[i * lda + j];
            for (int k = 0; k < j; k++) v -= a[i * lda + k] * a[j * lda + k];
            a[i * lda + j] = v / d;
        }
    }
    return 0;
}

/* solve L L^T x = b in place for one right-hand side (stride 1) */
static void chol_solve(int n, const double *l, int lda, double *b)
{
    for (int i = 0; i < n; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++) v -= l[i * lda + k] * b[k];
        b[i] = v / l[i * lda + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < n; k++) v -= l[k * lda + i] * b[k];
        b[i] = v / l[i * lda + i];
    }
}

/* the reciprocals of a Cholesky factor's diagonal, for the substitutions below (one division each, not one per
 * right-hand side) */
static void chol_inverse_diagonal(int n, const double *l, int lda, double *inv)
{
    for (int i = 0; i < n; i++) inv[i] = 1.0 / l[i * lda + i];
}

/* L y = b in place (forward substitution) */
static void chol_forward(int n, const double *l, int lda, const double *inv, double *b)
{
    for (int i = 0; i < n; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++) v -= l[i * lda + k] * b[k];
        b[i] = v * inv[i];
    }
}

/* L^T x = y in place (back substitution) */
static void chol_backward(int n, const double *l, int lda, const double *inv, double *b)
{
    for (int i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < n; k++) v -= l[k * lda + i] * b[k];
        b[i] = v * inv[i];
    }
}

/* LU with partial pivoting; solves a x = b (a destroyed, b overwritten); -1 when singular */
static int lu_solve(int n, double *a, int lda, double *b)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        double best = fabs(a[k * lda + k]);
        for (int i = k + 1; i < n; i++)
            if (fabs(a[i * lda + k]) > best) { best = fabs(a[i * lda + k]); p = i; }
        if (!(best > 0.0)) return -1;
        if (p != k) {
            for (int j = 0; j < n; j++) { double t = a[k * lda + j]; a[k * lda + j] = a[p * lda + j]; a[p * lda + j] = t; }
            double t = b[k]; b[k] = b[p]; b[p] = t;
        }
        for (int i = k + 1; i < n; i++) {
            double f = a[i * lda + k] / a[k * lda + k];
            if (f == 0.0) continue;
            for (int j = k + 1; j < n; j++) a[i * lda + j] -= f * a[k * lda + j];
            b[i] -= f * b[k];
        }
    }
    for (int i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (int j = i + 1; j < n; j++) v -= a[i * lda + j] * b[j];
        b[i] = v / a[i * lda + i];
    }
    return 0;
}

/* 2-norm condition number of a rows x cols matrix (row-major, leading dimension lda) by a one-sided
 * Jacobi SVD (Demmel-Veselic) of the matrix or its transpose, whichever has fewer columns */
static double condition_number_from(int rows, int cols, const double *a, int lda, double *warm)
{
    double b[MAXN > 6 ? MAXN : 6][MAXN > 6 ? MAXN : 6]; /* columns of B: b[column][row] */
    double a0[MAXN > 6 ? MAXN : 6][MAXN > 6 ? MAXN : 6];
    int m, k;
    if (cols <= rows) {
        m = rows; k = cols;
        for (int j = 0; j < k; j++)
            for (int i = 0; i < m; i++) a0[j][i] = a[i * lda + j];
    } else {
        m = cols; k = rows;
        for (int j = 0; j < k; j++)
            for (int i = 0; i < m; i++) a0[j][i] = a[j * lda + i];
    }
    /* warm start: B = A V with the last call's orthogonal V (k x k, row-major), which leaves the singular
     * values as they are and makes B's columns nearly orthogonal when A moved little */
    double *V = warm && k <= 6 ? warm + 1 : NULL;
    if (V && warm[0] == (double)k) {
        for (int j = 0; j < k; j++)
            for (int i = 0; i < m; i++) {
                double v = 0.0;
                for (int l = 0; l < k; l++) v += a0[l][i] * V[l * k + j];
                b[j][i] = v;
            }
    } else {
        memcpy(b, a0, sizeof b);
        if (V) {
            for (int i = 0; i < k * k; i++) V[i] = 0.0;
            for (int i = 0; i < k; i++) V[i * k + i] = 1.0;
            warm[0] = k;
        }
    }
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int p = 0; p < k - 1; p++)
            for (int q = p + 1; q < k; q++) {
                double al = 0.0, be = 0.0, ga = 0.0;
                for (int i = 0; i < m; i++) { al += b[p][i] * b[p][i]; be += b[q][i] * b[q][i]; ga += b[p][i] * b[q][i]; }
                /* columns orthogonal to 1e-9 of their norms: the singular values are then exact to
                 * ~1e-18 relative (their error is second order in the remaining coupling) */
                if (ga == 0.0 || fabs(ga) <= 1e-9 * sqrt(al * be)) continue;
                rotated = 1;
                double zeta = (be - al) / (2.0 * ga);
                double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                for (int i = 0; i < m; i++) {
                    double x = b[p][i], y = b[q][i];
                    b[p][i] = c * x - s * y;
                    b[q][i] = s * x + c * y;
                }
                if (V)
                    for (int i = 0; i < k; i++) {
                        double x = V[i * k + p], y = V[i * k + q];
                        V[i * k + p] = c * x - s * y;
                        V[i * k + q] = s * x + c * y;
                    }
            }
        if (!rotated) break;
    }
    double smax = 0.0, smin = INFINITY;
    for (int j = 0; j < k; j++) {
        double v = 0.0;
        for (int i = 0; i < m; i++) v += b[j][i] * b[j][i];
        v = sqrt(v);
        if (v > smax) smax = v;
        if (v < smin) smin = v;
    }
    if (V && !(smin > 0.0 && isfinite(smax))) warm[0] = 0.0;  /* a rank-deficient or non-finite A: start cold next */
    return smin > 0.0 ? smax / smin : INFINITY;
}

static double condition_number(int rows, int cols, const double *a, int lda)
{
    return condition_number_from(rows, cols, a, lda, NULL);
}

/* rotation vector of a rotation matrix (the reference's rotation_log, same branches) */
static void rotation_log(const double *R, double *out)
{
    double vee[3] = {R[7] - R[5], R[2] - R[6], R[3] - R[1]};
    double vnorm = sqrt(dot3(vee, vee));
    double c = (R[0] + R[4] + R[8] - 1.0) / 2.0;
    double angle = atan2(0.5 * vnorm, c);
    double scale = vnorm > 1e-300 ? angle / vnorm : 0.5;
    for (int i = 0; i < 3; i++) out[i] = vee[i] * scale;
    if (c < -0.5) {
        double sym[9];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) sym[3 * i + j] = 0.5 * (R[3 * i + j] + R[3 * j + i]) - (i == j ? c : 0.0);
        int best = 0;
        for (int i = 1; i < 3; i++)
            if (sym[4 * i] > sym[4 * best]) best = i;
        double col[3] = {sym[best], sym[3 + best], sym[6 + best]};
        double nrm = sqrt(dot3(col, col));
        if (!(nrm > 0.0)) nrm = 1.0;
        double sign = (dot3(col, vee) / nrm < 0.0) ? -1.0 : 1.0;
        for (int i = 0; i < 3; i++) out[i] = sign * col[i] / nrm * angle;
    }
}

/* ------------------------------------------------------------------ model */

static int unpack(const double *c, Py_ssize_t len, Model *k)
{
    if (len < HEADER) return BAD_SIZES;
    k->r = (int)c[0];
    k->d = (int)c[1];
    if (k->r < 2 || k->r > MAXR || (k->d != 3 && k->d != 6)) return BAD_SIZES;
    for (int i = 0; i < 6; i++) k->rows[i] = (int)c[2 + i];
    for (int i = 0; i < k->d; i++)
        if (k->rows[i] < 0 || k->rows[i] > 5) return BAD_SIZES;
    k->g[0] = c[8]; k->g[1] = c[9]; k->g[2] = c[10];
    Py_ssize_t at = HEADER;
    int off = 0;
    for (int a = 0; a < k->r; a++) {
        if (at >= len) return BAD_SIZES;
        int n = (int)c[at];
        if (n < 1 || n > MAXN) return BAD_SIZES;
        k->n[a] = n;
        k->off[a] = off;
        k->arm[a] = c + at;
        off += n;
        at += ARM_HEAD + (Py_ssize_t)LINK * n;
    }
    if (at != len) return BAD_SIZES;
    k->N = off;
    return OK;
}

/* what arm_compute / chain_compute compute besides the kinematics (FK, J, J-dot q-dot, the ddq = 0 recursion) */
enum { ARM_KINEMATICS = 0, ARM_FORWARD = 1, ARM_INVERSE = 2 };

/* One arm: kinematics, and with dyn = ARM_FORWARD the Gibbs-Appell terms I_m, Re_m (gibbs_appell.arm_dynamics),
 * with ARM_INVERSE only the links' world inertias (what arm_torques needs). */
static void arm_compute(const double *ac, const double *q, const double *dq, const double *g, Arm *A, int dyn)
{
    const int n = (int)ac[0];
    const double *bp = ac + 1, *bR = ac + 4, *tp = ac + 13, *tR = ac + 16;
    const double *links = ac + ARM_HEAD;
    A->n = n;
    double Rp[9], pp[3];
    memcpy(Rp, bR, sizeof Rp);
    memcpy(pp, bp, sizeof pp);
    for (int i = 0; i < n; i++) {
        const double *L = links + LINK * i;
        double t[3], Rf[9], Rq[9];
        mv3(Rp, L, t);
        for (int x = 0; x < 3; x++) A->p[i][x] = pp[x] + t[x];
        mm3(Rp, L + 3, Rf);
        rotate_about_axis(Rf, L + 12, q[i], A->R[i], Rq);
        mv3(Rf, L + 12, A->z[i]);
        mv3(A->R[i], L + 16, t);
        for (int x = 0; x < 3; x++) A->c[i][x] = A->p[i][x] + t[x];
        memcpy(Rp, A->R[i], sizeof Rp);
        memcpy(pp, A->p[i], sizeof pp);
    }
    {
        double t[3];
        mv3(Rp, tp, t);
        for (int x = 0; x < 3; x++) A->pe[x] = pp[x] + t[x];
        mm3(Rp, tR, A->Re);
    }
    /* Jacobian: [z_j x (p_e - p_j); z_j]; twist */
    for (int x = 0; x < 6; x++) A->ve[x] = 0.0;
    for (int j = 0; j < n; j++) {
        double r[3] = {A->pe[0] - A->p[j][0], A->pe[1] - A->p[j][1], A->pe[2] - A->p[j][2]}, v[3];
        cross3(A->z[j], r, v);
        for (int x = 0; x < 3; x++) {
            A->J[x][j] = v[x];
            A->J[3 + x][j] = A->z[j][x];
            A->ve[x] += v[x] * dq[j];
            A->ve[3 + x] += A->z[j][x] * dq[j];
        }
    }
    /* forward recursion at ddq = 0 (kinematics.propagate_motion): the base accelerates upward by -g */
    double (*w)[3] = A->w, (*al)[3] = A->al, (*ac_)[3] = A->ac;
    double wp[3] = {0, 0, 0}, alp[3] = {0, 0, 0}, ap[3] = {-g[0], -g[1], -g[2]};
    for (int i = 0; i < n; i++) {
        double zq[3] = {A->z[i][0] * dq[i], A->z[i][1] * dq[i], A->z[i][2] * dq[i]}, t[3], u[3];
        if (i > 0) {
            double dd[3] = {A->p[i][0] - A->p[i - 1][0], A->p[i][1] - A->p[i - 1][1], A->p[i][2] - A->p[i - 1][2]};
            cross3(alp, dd, t);
            cross3(wp, dd, u);
            cross3(wp, u, u);
            for (int x = 0; x < 3; x++) ap[x] += t[x] + u[x];
        }
        cross3(wp, zq, t);
        for (int x = 0; x < 3; x++) {
            w[i][x] = wp[x] + zq[x];
            al[i][x] = alp[x] + t[x];
        }
        double rc[3] = {A->c[i][0] - A->p[i][0], A->c[i][1] - A->p[i][1], A->c[i][2] - A->p[i][2]};
        cross3(al[i], rc, t);
        cross3(w[i], rc, u);
        cross3(w[i], u, u);
        for (int x = 0; x < 3; x++) ac_[i][x] = ap[x] + t[x] + u[x];
        memcpy(wp, w[i], sizeof wp);
        memcpy(alp, al[i], sizeof alp);
    }
    {
        double re_[3] = {A->pe[0] - A->p[n - 1][0], A->pe[1] - A->p[n - 1][1], A->pe[2] - A->p[n - 1][2]}, t[3], u[3];
        cross3(al[n - 1], re_, t);
        cross3(w[n - 1], re_, u);
        cross3(w[n - 1], u, u);
        for (int x = 0; x < 3; x++) {
            A->jdq[x] = ap[x] + t[x] + u[x] + g[x];  /* the base's -g moves every point alike */
            A->jdq[3 + x] = al[n - 1][x];
        }
    }
    if (!dyn) return;
    for (int i = 0; i < n; i++) congruence3(A->R[i], links + LINK * i + 19, A->Iw[i]);
    if (dyn == ARM_INVERSE) return;  /* arm_torques does the rest for a given ddq, in O(n) */
    /* gradient of S at ddq = 0, tip to base: dS/dddq_j = z_j . sum_{i>=j} [n_i + (c_i - p_j) x f_i],
     * f_i = m_i a_ci, n_i = I_i alpha_i + w_i x I_i w_i; Re_m = -dS/dddq */
    double F[3] = {0, 0, 0}, Nm[3] = {0, 0, 0};
    for (int i = n - 1; i >= 0; i--) {
        const double m = links[LINK * i + 15];
        double f[3] = {m * ac_[i][0], m * ac_[i][1], m * ac_[i][2]}, iw[3], ia[3], t[3];
        mv3(A->Iw[i], w[i], iw);
        mv3(A->Iw[i], al[i], ia);
        cross3(w[i], iw, t);
        double nn[3] = {ia[0] + t[0], ia[1] + t[1], ia[2] + t[2]};
        if (i < n - 1) {  /* shift the outer links' moment from p_{i+1} to p_i */
            double dd[3] = {A->p[i + 1][0] - A->p[i][0], A->p[i + 1][1] - A->p[i][1], A->p[i + 1][2] - A->p[i][2]};
            cross3(dd, F, t);
            for (int x = 0; x < 3; x++) Nm[x] += t[x];
        }
        double rc[3] = {A->c[i][0] - A->p[i][0], A->c[i][1] - A->p[i][1], A->c[i][2] - A->p[i][2]};
        cross3(rc, f, t);
        for (int x = 0; x < 3; x++) {
            Nm[x] += nn[x] + t[x];
            F[x] += f[x];
        }
        A->re[i] = -dot3(A->z[i], Nm);
    }
    /* Hessian of S: I_jk = z_j . (I_C z_k + (C - p_j) x m_C z_k x (C - p_k)) for j <= k, with the
     * composite body of links k..n (mass m_C, COM C, inertia I_C about C) */
    double mC = 0.0, C[3] = {0, 0, 0}, IC[9] = {0};
    for (int k = n - 1; k >= 0; k--) {
        const double m = links[LINK * k + 15];
        double mn = mC + m, Cn[3];
        for (int x = 0; x < 3; x++) Cn[x] = mn > 0.0 ? (mC * C[x] + m * A->c[k][x]) / mn : A->c[k][x];
        double d1[3] = {C[0] - Cn[0], C[1] - Cn[1], C[2] - Cn[2]};
        double d2[3] = {A->c[k][0] - Cn[0], A->c[k][1] - Cn[1], A->c[k][2] - Cn[2]};
        double s1 = dot3(d1, d1), s2 = dot3(d2, d2);
        for (int a = 0; a < 3; a++)
            for (int b = 0; b < 3; b++)
                IC[3 * a + b] += A->Iw[k][3 * a + b] + mC * ((a == b ? s1 : 0.0) - d1[a] * d1[b])
                                 + m * ((a == b ? s2 : 0.0) - d2[a] * d2[b]);
        mC = mn;
        memcpy(C, Cn, sizeof C);
        double icz[3], lev[3] = {C[0] - A->p[k][0], C[1] - A->p[k][1], C[2] - A->p[k][2]}, Fk[3];
        mv3(IC, A->z[k], icz);
        cross3(A->z[k], lev, Fk);
        for (int x = 0; x < 3; x++) Fk[x] *= mC;
        for (int j = 0; j <= k; j++) {
            double arm_[3] = {C[0] - A->p[j][0], C[1] - A->p[j][1], C[2] - A->p[j][2]}, t[3];
            cross3(arm_, Fk, t);
            double v = A->z[j][0] * (icz[0] + t[0]) + A->z[j][1] * (icz[1] + t[1]) + A->z[j][2] * (icz[2] + t[2]);
            A->M[j][k] = v;
            A->M[k][j] = v;
        }
    }
}

/* The arm's torques I_m ddq - Re_m for the joint accelerations ddq, without I_m: the gradient of the Gibbs
 * function S at the actual ddq (paper eq. 10, dS/dddq_j = z_j . sum_{i>=j} [n_i + (c_i - p_j) x f_i]).
 * The link accelerations are the ddq = 0 recursion of arm_compute plus their part linear in ddq, itself
 * recursive: alpha''_i = alpha''_{i-1} + z_i ddq_i, a''_{O,i} = a''_{O,i-1} + alpha''_{i-1} x (p_i - p_{i-1}),
 * a''_{c,i} = a''_{O,i} + alpha''_i x (c_i - p_i). O(n), as Pinocchio's rnea; needs arm_compute(ARM_INVERSE). */
static void arm_torques(const double *ac, const Arm *A, const double *ddq, double *tau)
{
    const int n = A->n;
    const double *links = ac + ARM_HEAD;
    double al[MAXN][3], acc[MAXN][3], aD[3] = {0, 0, 0}, oD[3] = {0, 0, 0};
    for (int i = 0; i < n; i++) {
        double t[3];
        if (i > 0) {
            const double dd[3] = {A->p[i][0] - A->p[i - 1][0], A->p[i][1] - A->p[i - 1][1], A->p[i][2] - A->p[i - 1][2]};
            cross3(aD, dd, t);
            for (int x = 0; x < 3; x++) oD[x] += t[x];
        }
        for (int x = 0; x < 3; x++) aD[x] += A->z[i][x] * ddq[i];
        const double rc[3] = {A->c[i][0] - A->p[i][0], A->c[i][1] - A->p[i][1], A->c[i][2] - A->p[i][2]};
        cross3(aD, rc, t);
        for (int x = 0; x < 3; x++) {
            al[i][x] = A->al[i][x] + aD[x];
            acc[i][x] = A->ac[i][x] + oD[x] + t[x];
        }
    }
    double F[3] = {0, 0, 0}, Nm[3] = {0, 0, 0};
    for (int i = n - 1; i >= 0; i--) {
        const double m = links[LINK * i + 15];
        double f[3] = {m * acc[i][0], m * acc[i][1], m * acc[i][2]}, iw[3], ia[3], t[3];
        mv3(A->Iw[i], A->w[i], iw);
        mv3(A->Iw[i], al[i], ia);
        cross3(A->w[i], iw, t);
        if (i < n - 1) {
            const double dd[3] = {A->p[i + 1][0] - A->p[i][0], A->p[i + 1][1] - A->p[i][1], A->p[i + 1][2] - A->p[i][2]};
            double u[3];
            cross3(dd, F, u);
            for (int x = 0; x < 3; x++) Nm[x] += u[x];
        }
        const double rc[3] = {A->c[i][0] - A->p[i][0], A->c[i][1] - A->p[i][1], A->c[i][2] - A->p[i][2]};
        double u[3];
        cross3(rc, f, u);
        for (int x = 0; x < 3; x++) {
            Nm[x] += ia[x] + t[x] + u[x];
            F[x] += f[x];
        }
        tau[i] = dot3(A->z[i], Nm);
    }
}

/* Everything the closed chain needs at (q, dq) (closed_chain.chain_terms), reduced to the task rows. */
static void chain_compute(const Model *k, const double *obj, const double *q, const double *dq, Chain *C, int dyn)
{
    const int r = k->r, d = k->d;
    for (int a = 0; a < r; a++) arm_compute(k->arm[a], q + k->off[a], dq + k->off[a], k->g, &C->arm[a], dyn);
    const double *w = C->arm[0].ve + 3;
    memcpy(C->omega, w, sizeof C->omega);
    mm3(C->arm[0].Re, k->arm[0] + 28, C->Rc);
    for (int a = 0; a < r; a++) {
        const Arm *A = &C->arm[a];
        const double *gp = k->arm[a] + 25;
        mv3(A->Re, gp, C->s[a]);
        const double *s = C->s[a];
        double W6[6][6], Wi6[6][6];
        memset(W6, 0, sizeof W6);
        memset(Wi6, 0, sizeof Wi6);
        for (int x = 0; x < 6; x++) W6[x][x] = Wi6[x][x] = 1.0;
        const double S[9] = {0.0, -s[2], s[1], s[2], 0.0, -s[0], -s[1], s[0], 0.0};
        for (int x = 0; x < 3; x++)
            for (int y = 0; y < 3; y++) {
                W6[3 + x][y] = -S[3 * x + y];
                Wi6[3 + x][y] = S[3 * x + y];
            }
        double lever[3], b6[6] = {0, 0, 0, 0, 0, 0};
        cross3(w, s, lever);
        cross3(w, lever, b6);
        for (int x = 0; x < d; x++) {
            const int rx = k->rows[x];
            for (int y = 0; y < d; y++) {
                C->W[a][x][y] = W6[rx][k->rows[y]];
                C->Wi[a][x][y] = Wi6[rx][k->rows[y]];
            }
            for (int j = 0; j < A->n; j++) C->Jr[a][x][j] = A->J[rx][j];
            C->jdq[a][x] = A->jdq[rx];
            C->beta[a][x] = b6[rx];
        }
    }
    /* the object (object_dynamics): diag(m I, R K R^T), [-m g; w x K w] */
    const double m = obj[0];
    congruence3(C->Rc, obj + 1, C->Kw);
    double M6[6][6], h6[6], kw[3];
    memset(M6, 0, sizeof M6);
    for (int x = 0; x < 3; x++) {
        M6[x][x] = m;
        for (int y = 0; y < 3; y++) M6[3 + x][3 + y] = C->Kw[3 * x + y];
        h6[x] = -m * k->g[x];
    }
    mv3(C->Kw, w, kw);
    cross3(w, kw, h6 + 3);
    for (int x = 0; x < d; x++) {
        for (int y = 0; y < d; y++) C->Mc[x][y] = M6[k->rows[x]][k->rows[y]];
        C->hc[x] = h6[k->rows[x]];
    }
    /* J_c = W_1^-T J_1, c_1 = W_1^-T (Jdot_1 dq_1 + beta_1) */
    const int n0 = C->arm[0].n;
    for (int x = 0; x < d; x++) {
        double cv = 0.0;
        for (int y = 0; y < d; y++) cv += C->Wi[0][y][x] * (C->jdq[0][y] + C->beta[0][y]);
        C->c1[x] = cv;
        for (int j = 0; j < n0; j++) {
            double v = 0.0;
            for (int y = 0; y < d; y++) v += C->Wi[0][y][x] * C->Jr[0][y][j];
            C->Jc[x][j] = v;
        }
    }
}

/* acc = J_c ddq_1 + c_1 and Y = M_c acc + h_c (distribution.object_motion_wrench) */
static void object_motion(const Model *k, const Chain *C, const double *ddq0, double *acc, double *y)
{
    const int d = k->d, n0 = C->arm[0].n;
    for (int x = 0; x < d; x++) {
        double v = C->c1[x];
        for (int j = 0; j < n0; j++) v += C->Jc[x][j] * ddq0[j];
        acc[x] = v;
    }
    for (int x = 0; x < d; x++) {
        double v = C->hc[x];
        for (int y2 = 0; y2 < d; y2++) v += C->Mc[x][y2] * acc[y2];
        y[x] = v;
    }
}

/* ------------------------------------------------------------------ forward dynamics (eqs. 20-27) */

/* The merged model's inertia I~ (closed_chain.merged_model: the object merged into arm 1, block diagonal over the
 * arms), factored block by block: I~_a = L_a L_a^T, with the reciprocals of the factors' diagonals */
typedef struct {
    double L[MAXR][MAXN][MAXN], inv[MAXR][MAXN];
} MergedInertia;

static int merged_inertia(const Model *k, const Chain *C, MergedInertia *I)
{
    const int r = k->r, d = k->d, n0 = C->arm[0].n;
    for (int a = 0; a < r; a++)
        for (int i = 0; i < C->arm[a].n; i++)
            for (int j = 0; j < C->arm[a].n; j++) I->L[a][i][j] = C->arm[a].M[i][j];
    double mj[6][MAXN];  /* I~_1 = I_1 + J_c^T M_c J_c */
    for (int p = 0; p < d; p++)
        for (int j = 0; j < n0; j++) {
            double v = 0.0;
            for (int y = 0; y < d; y++) v += C->Mc[p][y] * C->Jc[y][j];
            mj[p][j] = v;
        }
    for (int i = 0; i < n0; i++)
        for (int j = 0; j < n0; j++) {
            double u = 0.0;
            for (int p = 0; p < d; p++) u += C->Jc[p][i] * mj[p][j];
            I->L[0][i][j] += u;
        }
    for (int a = 0; a < r; a++) {
        if (cholesky(C->arm[a].n, &I->L[a][0][0], MAXN)) return SINGULAR_BLOCK;
        chol_inverse_diagonal(C->arm[a].n, &I->L[a][0][0], MAXN, I->inv[a]);
    }
    return OK;
}

/* out = x - I~^-1 Lambda^T f with f = S^-1 (Lambda x - gamma), S = Lambda I~^-1 Lambda^T: the point nearest to x
 * in the metric of I~ with Lambda out = gamma (the grasp constraints, eqs. 14-19; Lambda's arm-1 part
 * -W_k^T J_c, arm k's own part J_k). With Z0 = L_1^-1 (arm-1 part)^T and Zk = L_k^-1 J_k^T (forward
 * substitutions only) S = Z0^T Z0 + Zk^T Zk and I~^-1 Lambda^T f = L^-T (Z f). gam NULL: gamma = 0. f (nc) out. */
static int constrained(const Model *k, const Chain *C, const MergedInertia *I, const double *x, const double *gam,
                       double *out, double *f)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d, n0 = C->arm[0].n;
    double Z0[MAXC][MAXN], Zk[MAXC][MAXN], S[MAXC][MAXC];
    for (int kk = 1; kk < r; kk++)
        for (int a = 0; a < d; a++) {
            const int i = (kk - 1) * d + a;
            double v = gam ? -gam[i] : 0.0;
            for (int j = 0; j < n0; j++) {
                double l = 0.0;
                for (int b = 0; b < d; b++) l += C->W[kk][b][a] * C->Jc[b][j];
                Z0[i][j] = -l;
                v -= l * x[j];
            }
            for (int j = 0; j < C->arm[kk].n; j++) {
                Zk[i][j] = C->Jr[kk][a][j];
                v += C->Jr[kk][a][j] * x[k->off[kk] + j];
            }
            f[i] = v;
            chol_forward(n0, &I->L[0][0][0], MAXN, I->inv[0], Z0[i]);
            chol_forward(C->arm[kk].n, &I->L[kk][0][0], MAXN, I->inv[kk], Zk[i]);
        }
    for (int i = 0; i < nc; i++) {
        const int ki = i / d + 1;
        for (int i2 = 0; i2 <= i; i2++) {
            double sv = 0.0;
            for (int j = 0; j < n0; j++) sv += Z0[i][j] * Z0[i2][j];
            if (i2 / d + 1 == ki)
                for (int j = 0; j < C->arm[ki].n; j++) sv += Zk[i][j] * Zk[i2][j];
            S[i][i2] = sv;
            S[i2][i] = sv;
        }
    }
    if (cholesky(nc, &S[0][0], MAXC)) return SINGULAR_SCHUR;
    chol_solve(nc, &S[0][0], MAXC, f);
    double u[MAXN];
    for (int j = 0; j < n0; j++) {
        double v = 0.0;
        for (int i = 0; i < nc; i++) v += Z0[i][j] * f[i];
        u[j] = v;
    }
    chol_backward(n0, &I->L[0][0][0], MAXN, I->inv[0], u);
    for (int j = 0; j < n0; j++) out[j] = x[j] - u[j];
    for (int kk = 1; kk < r; kk++) {
        const int nk = C->arm[kk].n;
        for (int j = 0; j < nk; j++) {
            double v = 0.0;
            for (int a = 0; a < d; a++) v += Zk[(kk - 1) * d + a][j] * f[(kk - 1) * d + a];
            u[j] = v;
        }
        chol_backward(nk, &I->L[kk][0][0], MAXN, I->inv[kk], u);
        for (int j = 0; j < nk; j++) out[k->off[kk] + j] = x[k->off[kk] + j] - u[j];
    }
    return OK;
}

/* ddq of the closed chain under tau (eqs. 20-27): the unconstrained accelerations of the merged model
 * I~^-1 (Re~ + tau), then the constrained point nearest to them (constrained), gamma the constraints' bias */
static int forward_dynamics(const Model *k, const Chain *C, const double *tau, double *ddq, double *wrench)
{
    const int r = k->r, d = k->d, n0 = C->arm[0].n;
    MergedInertia I;
    double x[MAXJ], gam[MAXC], f[MAXC];
    int rc;
    if ((rc = merged_inertia(k, C, &I))) return rc;
    for (int a = 0; a < r; a++)
        for (int i = 0; i < C->arm[a].n; i++) x[k->off[a] + i] = C->arm[a].re[i] + tau[k->off[a] + i];
    {  /* the object's bias on arm 1: - J_c^T (M_c c_1 + h_c) */
        double mc[6];
        for (int p = 0; p < d; p++) {
            mc[p] = C->hc[p];
            for (int y = 0; y < d; y++) mc[p] += C->Mc[p][y] * C->c1[y];
        }
        for (int i = 0; i < n0; i++) {
            double v = 0.0;
            for (int p = 0; p < d; p++) v += C->Jc[p][i] * mc[p];
            x[i] -= v;
        }
    }
    for (int a = 0; a < r; a++) {
        chol_forward(C->arm[a].n, &I.L[a][0][0], MAXN, I.inv[a], x + k->off[a]);
        chol_backward(C->arm[a].n, &I.L[a][0][0], MAXN, I.inv[a], x + k->off[a]);
    }
    for (int kk = 1; kk < r; kk++)
        for (int a = 0; a < d; a++) {
            double gv = -C->beta[kk][a] - C->jdq[kk][a];
            for (int b = 0; b < d; b++) gv += C->W[kk][b][a] * C->c1[b];
            gam[(kk - 1) * d + a] = gv;
        }
    if ((rc = constrained(k, C, &I, x, gam, ddq, f))) return rc;
    if (wrench) {  /* F_1 = W_1^-1 (Y - sum_k W_k F_k) */
        double acc[6], y[6], rest[6];
        object_motion(k, C, ddq, acc, y);
        memcpy(rest, y, sizeof rest);
        for (int kk = 1; kk < r; kk++)
            for (int a = 0; a < d; a++) {
                for (int b = 0; b < d; b++) rest[a] -= C->W[kk][a][b] * f[(kk - 1) * d + b];
                wrench[kk * d + a] = f[(kk - 1) * d + a];
            }
        for (int a = 0; a < d; a++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->Wi[0][a][b] * rest[b];
            wrench[a] = v;
        }
    }
    for (int i = 0; i < k->N; i++)
        if (!isfinite(ddq[i])) return NON_FINITE;
    return OK;
}

/* largest disagreement on the object's pose and of the velocity constraint (simulation.Integrator) */
static double violation(const Model *k, const Chain *C, const double *dq)
{
    const int r = k->r, d = k->d, n0 = C->arm[0].n;
    double worst = 0.0, p0[3], R0[9];
    for (int x = 0; x < 3; x++) p0[x] = C->arm[0].pe[x] + C->s[0][x];
    memcpy(R0, C->Rc, sizeof R0);
    for (int kk = 1; kk < r; kk++) {
        for (int a = 0; a < d; a++) {  /* Lambda dq */
            double v = 0.0;
            for (int j = 0; j < n0; j++) {
                double l = 0.0;
                for (int b = 0; b < d; b++) l += C->W[kk][b][a] * C->Jc[b][j];
                v -= l * dq[j];
            }
            for (int j = 0; j < C->arm[kk].n; j++) v += C->Jr[kk][a][j] * dq[k->off[kk] + j];
            if (fabs(v) > worst) worst = fabs(v);
        }
        double Rk[9];
        mm3(C->arm[kk].Re, k->arm[kk] + 28, Rk);
        for (int x = 0; x < 3; x++) {
            double e = fabs(C->arm[kk].pe[x] + C->s[kk][x] - p0[x]);
            if (e > worst) worst = e;
        }
        for (int x = 0; x < 9; x++)
            if (fabs(Rk[x] - R0[x]) > worst) worst = fabs(Rk[x] - R0[x]);
    }
    return worst;
}

/* ------------------------------------------------------------------ projection onto the constraints */

/* loop residual [p_m - p_1; log(R_m R_1^T)] reduced to the task rows, (r-1) d values (kinematics.loop_closure_residual) */
static void loop_residual(const Model *k, const Chain *C, double *res)
{
    double p0[3], R0[9];
    for (int x = 0; x < 3; x++) p0[x] = C->arm[0].pe[x] + C->s[0][x];
    for (int kk = 1; kk < k->r; kk++) {
        double Rk[9], rel[9], r6[6];
        mm3(C->arm[kk].Re, k->arm[kk] + 28, Rk);
        mm3(C->arm[0].Re, k->arm[0] + 28, R0);
        for (int x = 0; x < 3; x++) r6[x] = C->arm[kk].pe[x] + C->s[kk][x] - p0[x];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) rel[3 * i + j] = Rk[3 * i] * R0[3 * j] + Rk[3 * i + 1] * R0[3 * j + 1] + Rk[3 * i + 2] * R0[3 * j + 2];
        rotation_log(rel, r6 + 3);
        for (int x = 0; x < k->d; x++) res[(kk - 1) * k->d + x] = r6[k->rows[x]];
    }
}

/* Close the loop (closed_chain.project_position): Gauss-Newton on the loop residual with minimum-norm
 * corrections dq = -G^T (G G^T)^-1 res, G = d(residual)/dq (closure_jacobian); 0, or -1 if it does not converge */
static int project_position(const Model *k, const double *obj, double *q, double tol, int max_iterations)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d, n0 = k->n[0];
    const double zeros[MAXJ] = {0};
    double res[MAXC], norm = INFINITY;
    Chain C;
    for (int it = 0; it < max_iterations; it++) {
        chain_compute(k, obj, q, zeros, &C, 0);
        loop_residual(k, &C, res);
        norm = 0.0;
        for (int i = 0; i < nc; i++)
            if (fabs(res[i]) > norm || isnan(res[i])) norm = fabs(res[i]);
        if (norm <= tol) return 0;
        /* G rows: arm 1 columns -J_c, arm k columns W_k^-T J_k */
        double G0[MAXC][MAXN], Gk[MAXC][MAXN], H[MAXC][MAXC], y[MAXC];
        for (int kk = 1; kk < r; kk++)
            for (int a = 0; a < d; a++) {
                const int i = (kk - 1) * d + a;
                for (int j = 0; j < n0; j++) G0[i][j] = -C.Jc[a][j];
                for (int j = 0; j < C.arm[kk].n; j++) {
                    double v = 0.0;
                    for (int b = 0; b < d; b++) v += C.Wi[kk][b][a] * C.Jr[kk][b][j];
                    Gk[i][j] = v;
                }
            }
        for (int i = 0; i < nc; i++) {
            y[i] = res[i];
            for (int i2 = 0; i2 <= i; i2++) {
                double v = 0.0;
                for (int j = 0; j < n0; j++) v += G0[i][j] * G0[i2][j];
                if (i / d == i2 / d)
                    for (int j = 0; j < C.arm[i / d + 1].n; j++) v += Gk[i][j] * Gk[i2][j];
                H[i][i2] = v;
                H[i2][i] = v;
            }
        }
        if (cholesky(nc, &H[0][0], MAXC)) return -1;
        chol_solve(nc, &H[0][0], MAXC, y);
        for (int j = 0; j < n0; j++) {
            double v = 0.0;
            for (int i = 0; i < nc; i++) v += G0[i][j] * y[i];
            q[j] -= v;
        }
        for (int kk = 1; kk < r; kk++)
            for (int j = 0; j < C.arm[kk].n; j++) {
                double v = 0.0;
                for (int a = 0; a < d; a++) v += Gk[(kk - 1) * d + a][j] * y[(kk - 1) * d + a];
                q[k->off[kk] + j] -= v;
            }
    }
    return norm <= (tol > 1e-9 ? tol : 1e-9) ? 0 : -1;
}

/* the rates closest to dq in the metric of I~ with Lambda dq = 0 (closed_chain.project_velocity):
 * dq - I~^-1 Lambda^T (Lambda I~^-1 Lambda^T)^-1 Lambda dq */
static int project_velocity(const Model *k, const double *obj, const double *q, double *dq)
{
    Chain C;
    MergedInertia I;
    double f[MAXC], x[MAXJ];
    int rc;
    chain_compute(k, obj, q, dq, &C, 1);
    if ((rc = merged_inertia(k, &C, &I))) return rc;
    memcpy(x, dq, sizeof(double) * k->N);
    return constrained(k, &C, &I, x, NULL, dq, f);
}

static int rk4_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
                    double *q_out, double *dq_out, double *viol)
{
    const int N = k->N;
    double k1[MAXJ], k2[MAXJ], k3[MAXJ], k4[MAXJ], q2[MAXJ], v2[MAXJ], q3[MAXJ], v3[MAXJ], q4[MAXJ], v4[MAXJ];
    Chain C;
    int rc;
    chain_compute(k, obj, q, dq, &C, 1);
    if ((rc = forward_dynamics(k, &C, tau, k1, NULL))) return rc;
    for (int i = 0; i < N; i++) { q2[i] = q[i] + 0.5 * h * dq[i]; v2[i] = dq[i] + 0.5 * h * k1[i]; }
    chain_compute(k, obj, q2, v2, &C, 1);
    if ((rc = forward_dynamics(k, &C, tau, k2, NULL))) return rc;
    for (int i = 0; i < N; i++) { q3[i] = q[i] + 0.5 * h * v2[i]; v3[i] = dq[i] + 0.5 * h * k2[i]; }
    chain_compute(k, obj, q3, v3, &C, 1);
    if ((rc = forward_dynamics(k, &C, tau, k3, NULL))) return rc;
    for (int i = 0; i < N; i++) { q4[i] = q[i] + h * v3[i]; v4[i] = dq[i] + h * k3[i]; }
    chain_compute(k, obj, q4, v4, &C, 1);
    if ((rc = forward_dynamics(k, &C, tau, k4, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q_out[i] = q[i] + h / 6.0 * (dq[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
        dq_out[i] = dq[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (!(isfinite(q_out[i]) && isfinite(dq_out[i]))) return NON_FINITE;
    }
    chain_compute(k, obj, q_out, dq_out, &C, 0);
    *viol = violation(k, &C, dq_out);
    return OK;
}

/* the object's state through arm 1 (eq. 13): out = [position of C 3, rotation 9, twist [v_C; w] 6] */
static void object_state(const Model *k, const double *q, const double *dq, double *o)
{
    Arm A;
    arm_compute(k->arm[0], q, dq, k->g, &A, 0);
    double s[3], t[3];
    mv3(A.Re, k->arm[0] + 25, s);
    for (int x = 0; x < 3; x++) o[x] = A.pe[x] + s[x];
    mm3(A.Re, k->arm[0] + 28, o + 3);
    cross3(A.ve + 3, s, t);
    for (int x = 0; x < 3; x++) {
        o[12 + x] = A.ve[x] + t[x];
        o[15 + x] = A.ve[3 + x];
    }
}

/* One step of the plant (simulation.Integrator.step): rk4_step, then, when the new state's violation exceeds
 * trigger, the projection onto the constraint manifold (project_position to tol, project_velocity; as project()),
 * then what the plant publishes
 * of the new state. info = [violation after the RK4 step, 1 projected / 0 not needed / -1 Gauss-Newton did not
 * close (q_out, dq_out are then the RK4 step's), largest |dq_out|, object state 18 (as object_state)] */
#define PLANT_INFO 21
static int plant_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
                      double trigger, double tol, double *q_out, double *dq_out, double *info)
{
    double viol = 0.0;
    int rc = rk4_step(k, obj, q, dq, tau, h, q_out, dq_out, &viol);
    if (rc) return rc;
    info[0] = viol;
    info[1] = 0.0;
    if (viol > trigger) {
        double qp[MAXJ], dqp[MAXJ];
        memcpy(qp, q_out, sizeof(double) * k->N);
        memcpy(dqp, dq_out, sizeof(double) * k->N);
        if (project_position(k, obj, qp, tol, 20) == 0) {
            if ((rc = project_velocity(k, obj, qp, dqp))) return rc;
            memcpy(q_out, qp, sizeof(double) * k->N);
            memcpy(dq_out, dqp, sizeof(double) * k->N);
            info[1] = 1.0;
        } else {
            info[1] = -1.0;
        }
    }
    double speed = 0.0;
    for (int i = 0; i < k->N; i++) {
        if (!(isfinite(q_out[i]) && isfinite(dq_out[i]))) return NON_FINITE;
        if (fabs(dq_out[i]) > speed) speed = fabs(dq_out[i]);
    }
    info[2] = speed;
    object_state(k, q_out, dq_out, info + 3);
    return OK;
}

/* ------------------------------------------------------------------ inverse dynamics (eqs. 28-35) */

/* Output of one sample and payload: [tau N, grasp wrenches r d, internal (r-1) d, Y d, acc d]
 * (PARTS: [tau_0 N, f_0 r d, G N x nc, V r d x nc, Y d, acc d]). */
static Py_ssize_t y_offset(const Model *k, int method)
{
    const int N = k->N, r = k->r, d = k->d, nc = (r - 1) * d;
    if (method == PARTS) return N + r * d + (Py_ssize_t)N * nc + (Py_ssize_t)r * d * nc;
    return N + r * d + nc;
}

/* ... then [Y d, acc d] and for BOUNDED one more value: 1 when the envelope could be kept, else 0 */
static Py_ssize_t id_size(const Model *k, int method) { return y_offset(k, method) + 2 * k->d + (method == BOUNDED); }

/* the motors' torque-speed envelope at rates dq (capacity.torque_envelope, eq. 36) */
static void envelope(const Model *k, const double *dq, double *lo, double *hi)
{
    for (int a = 0; a < k->r; a++)
        for (int j = 0; j < k->n[a]; j++) {
            const double *L = k->arm[a] + ARM_HEAD + LINK * j;
            const double ts = L[28], slope = ts / L[29], v = dq[k->off[a] + j];
            lo[k->off[a] + j] = -ts - slope * v;
            hi[k->off[a] + j] = ts - slope * v;
        }
}

/* ------------------------------------------------------------------ bounded: the least-distance QP */

#define MAXQ (2 * MAXJ + 2 * MAXC)  /* constraints: both envelope sides of every joint, the box */

/* least squares on the passive columns of E (p x m, column-major) by Householder QR; -1 if rank deficient */
static int passive_lsq(int p, int m, const double *e, const int *passive, const double *f, double *s)
{
    double a[MAXC + 1][MAXC + 1], b[MAXC + 1], v[MAXC + 1];  /* a[column][row] */
    int cols[MAXC + 1], kcols = 0;
    for (int j = 0; j < m; j++) {
        s[j] = 0.0;
        if (passive[j]) {
            if (kcols == p) return -1;
            cols[kcols] = j;
            memcpy(a[kcols], e + (Py_ssize_t)j * p, sizeof(double) * p);
            kcols++;
        }
    }
    memcpy(b, f, sizeof(double) * p);
    for (int c = 0; c < kcols; c++) {
        double norm = 0.0;
        for (int i = c; i < p; i++) norm += a[c][i] * a[c][i];
        norm = sqrt(norm);
        if (!(norm > 0.0)) return -1;
        const double alpha = a[c][c] > 0.0 ? -norm : norm;
        double vn = 0.0;
        for (int i = c; i < p; i++) v[i] = a[c][i];
        v[c] -= alpha;
        for (int i = c; i < p; i++) vn += v[i] * v[i];
        a[c][c] = alpha;
        for (int i = c + 1; i < p; i++) a[c][i] = 0.0;
        if (vn > 0.0) {
            for (int x = c + 1; x < kcols; x++) {
                double dot = 0.0;
                for (int i = c; i < p; i++) dot += v[i] * a[x][i];
                dot *= 2.0 / vn;
                for (int i = c; i < p; i++) a[x][i] -= dot * v[i];
            }
            double dot = 0.0;
            for (int i = c; i < p; i++) dot += v[i] * b[i];
            dot *= 2.0 / vn;
            for (int i = c; i < p; i++) b[i] -= dot * v[i];
        }
    }
    for (int c = kcols - 1; c >= 0; c--) {
        double x = b[c];
        for (int y = c + 1; y < kcols; y++) x -= a[y][c] * s[cols[y]];
        if (fabs(a[c][c]) <= 1e-14 * fabs(a[0][0])) return -1;
        s[cols[c]] = x / a[c][c];
    }
    return 0;
}

/* Lawson-Hanson NNLS (Solving Least Squares Problems, ch. 23): min |E u - f| subject to u >= 0 */
static void nnls(int p, int m, const double *e, const double *f, double *u)
{
    int passive[MAXQ];
    double s[MAXQ], r[MAXC + 1];
    double scale = 0.0;
    for (Py_ssize_t i = 0; i < (Py_ssize_t)p * m; i++)
        if (fabs(e[i]) > scale) scale = fabs(e[i]);
    const double tol = 10.0 * 2.220446049250313e-16 * (p > m ? p : m) * (scale > 0.0 ? scale : 1.0);
    for (int j = 0; j < m; j++) { u[j] = 0.0; passive[j] = 0; }
    for (int outer = 0; outer < 3 * m; outer++) {
        for (int i = 0; i < p; i++) {
            double v = f[i];
            for (int j = 0; j < m; j++) v -= e[(Py_ssize_t)j * p + i] * u[j];
            r[i] = v;
        }
        int t = -1;
        double best = tol;
        for (int j = 0; j < m; j++) {
            if (passive[j]) continue;
            double v = 0.0;
            for (int i = 0; i < p; i++) v += e[(Py_ssize_t)j * p + i] * r[i];
            if (v > best) { best = v; t = j; }
        }
        if (t < 0) return;
        passive[t] = 1;
        int solved = 0;
        for (int inner = 0; inner < 3 * m; inner++) {
            if (passive_lsq(p, m, e, passive, f, s)) break;
            double alpha = INFINITY;
            int first = -1;  /* the passive coefficient that reaches zero first */
            for (int j = 0; j < m; j++)
                if (passive[j] && s[j] <= 0.0) {
                    double a = u[j] / (u[j] - s[j]);
                    if (a < alpha) { alpha = a; first = j; }
                }
            if (first < 0) { solved = 1; break; }
            for (int j = 0; j < m; j++)
                if (passive[j]) {
                    u[j] += alpha * (s[j] - u[j]);
                    if (j == first || u[j] <= 0.0) { passive[j] = 0; u[j] = 0.0; }
                }
        }
        if (!solved) {  /* a degenerate step: keep what is feasible and stop */
            passive[t] = 0;
            return;
        }
        for (int j = 0; j < m; j++)
            if (passive[j]) u[j] = s[j];
    }
}

/* min 1/2 z^T H z + c^T z subject to A z <= b (bounded.least_distance_qp), H = R^T R given by R^-1:
 * returns 1 with z feasible, 0 with z the unconstrained minimiser when no z is feasible */
static int least_distance_qp(int nz, const double *rinv, const double *rtc, const double *zfree, int m,
                             const double *A, const double *b, double *z, double *ework)
{
    double az[MAXQ], u[MAXQ], f[MAXC + 1], res[MAXC + 1];
    int inside = 1;
    for (int j = 0; j < m; j++) {
        double v = 0.0;
        for (int i = 0; i < nz; i++) v += A[j * nz + i] * zfree[i];
        az[j] = v;
        if (v > b[j]) inside = 0;
    }
    memcpy(z, zfree, sizeof(double) * nz);
    if (inside) return 1;
    const int p = nz + 1;
    for (int j = 0; j < m; j++) {  /* E = [-(A R^-1)^T; A z_free - b] */
        for (int i = 0; i < nz; i++) {
            double v = 0.0;
            for (int x = 0; x < nz; x++) v += A[j * nz + x] * rinv[x * nz + i];
            ework[(Py_ssize_t)j * p + i] = -v;
        }
        ework[(Py_ssize_t)j * p + nz] = az[j] - b[j];
    }
    for (int i = 0; i < p; i++) f[i] = 0.0;
    f[nz] = 1.0;
    nnls(p, m, ework, f, u);
    for (int i = 0; i < p; i++) {
        double v = -f[i];
        for (int j = 0; j < m; j++) v += ework[(Py_ssize_t)j * p + i] * u[j];
        res[i] = v;
    }
    if (fabs(res[nz]) < 1e-12) return 0;
    double vv[MAXC];
    for (int i = 0; i < nz; i++) vv[i] = -res[i] / res[nz] - rtc[i];
    for (int i = 0; i < nz; i++) {
        double v = 0.0;
        for (int x = 0; x < nz; x++) v += rinv[i * nz + x] * vv[x];
        z[i] = v;
    }
    for (int j = 0; j < m; j++) {
        double v = 0.0;
        for (int i = 0; i < nz; i++) v += A[j * nz + i] * z[i];
        if (v > b[j] + 1e-9 * (1.0 + fabs(b[j]))) return 0;
    }
    return 1;
}

/* the internal wrench z of one sample (bounded._sample_qp): min 1/2 (tau0 + G z)^T Q (tau0 + G z) with the
 * envelope lo <= tau0 + G z <= hi (if use_envelope) and |z_i| <= zb_i; *feasible = envelope kept */
static int bounded_z(int N, int nz, const double *G, const double *tau0, const double *w, const double *lo,
                     const double *hi, const double *zb, int use_envelope, double *z, int *feasible)
{
    double H[MAXC][MAXC], c[MAXC], rinv[MAXC * MAXC], rtc[MAXC], zfree[MAXC];
    for (int i = 0; i < nz; i++) {
        double v = 0.0;
        for (int j = 0; j < N; j++) v += tau0[j] * w[j] * G[j * nz + i];
        c[i] = v;
        for (int i2 = 0; i2 <= i; i2++) {
            double h = 0.0;
            for (int j = 0; j < N; j++) h += G[j * nz + i] * w[j] * G[j * nz + i2];
            H[i][i2] = h;
            H[i2][i] = h;
        }
    }
    if (cholesky(nz, &H[0][0], MAXC)) return SINGULAR_GQG;
    /* R = L^T, R^-1 = (L^-1)^T: invert the lower factor column by column */
    for (int col = 0; col < nz; col++) {
        double x[MAXC];
        for (int i = 0; i < nz; i++) {
            double v = (i == col) ? 1.0 : 0.0;
            for (int y = 0; y < i; y++) v -= H[i][y] * x[y];
            x[i] = v / H[i][i];
        }
        for (int i = 0; i < nz; i++) rinv[col * nz + i] = x[i];  /* (L^-1)[i][col] = R^-1[col][i] */
    }
    for (int i = 0; i < nz; i++) {
        double v = 0.0;
        for (int x = 0; x < nz; x++) v += c[x] * rinv[x * nz + i];
        rtc[i] = v;
    }
    for (int i = 0; i < nz; i++) {
        double v = 0.0;
        for (int x = 0; x < nz; x++) v += rinv[i * nz + x] * rtc[x];
        zfree[i] = -v;
    }
    /* constraints: [G; -G; box] z <= [hi - tau0; tau0 - lo; bounds] */
    const int mbox_max = 2 * nz, menv = use_envelope ? 2 * N : 0;
    double *A = malloc(sizeof(double) * (size_t)(menv + mbox_max) * (nz > 0 ? nz : 1));
    double *b = malloc(sizeof(double) * (size_t)(menv + mbox_max + 1));
    double *ework = malloc(sizeof(double) * (size_t)(menv + mbox_max + 1) * (nz + 1));
    if (!A || !b || !ework) { free(A); free(b); free(ework); return BAD_SIZES; }
    int m = 0;
    for (int j = 0; j < menv / 2; j++, m++) {
        for (int i = 0; i < nz; i++) A[m * nz + i] = G[j * nz + i];
        b[m] = hi[j] - tau0[j];
    }
    for (int j = 0; j < menv / 2; j++, m++) {
        for (int i = 0; i < nz; i++) A[m * nz + i] = -G[j * nz + i];
        b[m] = tau0[j] - lo[j];
    }
    const int box_start = m;
    for (int sign = 1; sign >= -1; sign -= 2)
        for (int i = 0; i < nz; i++)
            if (isfinite(zb[i])) {
                for (int x = 0; x < nz; x++) A[m * nz + x] = (x == i) ? (double)sign : 0.0;
                b[m++] = zb[i];
            }
    int ok = 1;
    if (m > 0) ok = least_distance_qp(nz, rinv, rtc, zfree, m, A, b, z, ework);
    else memcpy(z, zfree, sizeof(double) * nz);
    if (!ok && use_envelope)
        least_distance_qp(nz, rinv, rtc, zfree, m - box_start, A + (Py_ssize_t)box_start * nz, b + box_start, z, ework);
    *feasible = ok;
    free(A);
    free(b);
    free(ework);
    return OK;
}

/* G = J^T V (distribution.internal_wrench_map), rows of all joints, nc columns (row-major, ld nc) */
static void internal_wrench_map(const Model *k, const Chain *C, double *G)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d;
    for (int i = 0; i < k->N * nc; i++) G[i] = 0.0;
    double g0[MAXN][6];  /* -J_1^T W_1^-1 */
    for (int j = 0; j < C->arm[0].n; j++)
        for (int a = 0; a < d; a++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->Jr[0][b][j] * C->Wi[0][b][a];
            g0[j][a] = -v;
        }
    for (int kk = 1; kk < r; kk++) {
        const int col = (kk - 1) * d;
        for (int j = 0; j < C->arm[0].n; j++)
            for (int a = 0; a < d; a++) G[j * nc + col + a] = g0[j][a];
        for (int j = 0; j < C->arm[kk].n; j++)
            for (int a = 0; a < d; a++) {
                double v = 0.0;
                for (int b = 0; b < d; b++) v += C->Jr[kk][b][j] * C->Wi[kk][b][a];
                G[(k->off[kk] + j) * nc + col + a] = v;
            }
    }
}

/* the torques and wrenches of a method for given arm torques I_m ddq_m - Re_m (distribution.distribute) */
/* bounded's settings: [internal force bound, internal moment bound (inf: none), keep the envelope (0/1)] and
 * the envelope at the sample's rates; out[id_size - 1] gets the feasibility flag */
typedef struct {
    const double *bounds, *lo, *hi;
} BoundedArgs;

/* what distribute computes once per sample and every payload of the sample shares: the internal-wrench map
 * G and, for optimal, the Cholesky factor of G^T Q G (neither depends on the payload) */
typedef struct {
    int have_g, have_h;
    double G[MAXJ * MAXC];
    double H[MAXC][MAXC];
} Shared;

static int distribute(const Model *k, const Chain *C, const double *obj, const double *tau_arm, const double *y,
                      int method, const double *weights, const BoundedArgs *ba, Shared *sh, double *out)
{
    const int N = k->N, r = k->r, d = k->d, nc = (r - 1) * d;
    double *tau = out, *F = out + N;
    /* f_0 = W^+ Y = (1/r) [W_m^-1 Y] */
    for (int a = 0; a < r; a++)
        for (int x = 0; x < d; x++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->Wi[a][x][b] * y[b];
            F[a * d + x] = v / r;
        }
    if (method == ZERO_INTERNAL_INERTIAL) {  /* F = M* W^T (W M* W^T)^-1 Y, M* = M_C / r */
        if (obj[0] <= 0.0) {
            for (int i = 0; i < r * d; i++) F[i] = 0.0;
        } else {
            double mwt[MAXR][6][6], A[6][6], xs[6];
            memset(A, 0, sizeof A);
            for (int a = 0; a < r; a++) {
                for (int x = 0; x < d; x++)
                    for (int z = 0; z < d; z++) {
                        double v = 0.0;
                        for (int b = 0; b < d; b++) v += C->Mc[x][b] / r * C->W[a][z][b];
                        mwt[a][x][z] = v;
                    }
                for (int x = 0; x < d; x++)
                    for (int z = 0; z < d; z++) {
                        double v = 0.0;
                        for (int b = 0; b < d; b++) v += C->W[a][x][b] * mwt[a][b][z];
                        A[x][z] += v;
                    }
            }
            memcpy(xs, y, sizeof(double) * d);
            if (lu_solve(d, &A[0][0], 6, xs)) return SINGULAR_INERTIAL;
            for (int a = 0; a < r; a++)
                for (int x = 0; x < d; x++) {
                    double v = 0.0;
                    for (int z = 0; z < d; z++) v += mwt[a][x][z] * xs[z];
                    F[a * d + x] = v;
                }
        }
    }
    /* tau = tau_arm + J^T F */
    for (int a = 0; a < r; a++)
        for (int j = 0; j < C->arm[a].n; j++) {
            double v = tau_arm[k->off[a] + j];
            for (int x = 0; x < d; x++) v += C->Jr[a][x][j] * F[a * d + x];
            tau[k->off[a] + j] = v;
        }
    if (method == OPTIMAL || method == PARTS || method == BOUNDED) {
        double *G = sh->G;
        if (!sh->have_g) {
            internal_wrench_map(k, C, G);
            sh->have_g = 1;
        }
        if (method == PARTS) {
            double *Gout = out + N + r * d, *V = Gout + (Py_ssize_t)N * nc;
            memcpy(Gout, G, sizeof(double) * N * nc);
            for (int i = 0; i < r * d * nc; i++) V[i] = 0.0;
            for (int kk = 1; kk < r; kk++)
                for (int x = 0; x < d; x++)
                    for (int b = 0; b < d; b++) {
                        V[(0 * d + x) * nc + (kk - 1) * d + b] = -C->Wi[0][x][b];
                        V[(kk * d + x) * nc + (kk - 1) * d + b] = C->Wi[kk][x][b];
                    }
            return OK;
        }
        double z[MAXC];
        if (method == BOUNDED) {
            double zb[MAXC];
            int feasible = 1;
            for (int i = 0; i < nc; i++) {
                double bnd = k->rows[i % d] < 3 ? ba->bounds[0] : ba->bounds[1];
                zb[i] = isnan(bnd) ? INFINITY : bnd;
            }
            int rc = bounded_z(N, nc, G, tau, weights, ba->lo, ba->hi, zb, ba->bounds[2] != 0.0, z, &feasible);
            if (rc) return rc;
            out[id_size(k, method) - 1] = feasible;
        } else {  /* z = -(G^T Q G)^-1 G^T Q tau_0 */
        for (int i = 0; i < nc; i++) {
            double v = 0.0;
            for (int j = 0; j < N; j++) v += G[j * nc + i] * weights[j] * tau[j];
            z[i] = -v;
        }
        if (!sh->have_h) {
            for (int i = 0; i < nc; i++)
                for (int i2 = 0; i2 <= i; i2++) {
                    double s = 0.0;
                    for (int j = 0; j < N; j++) s += G[j * nc + i] * weights[j] * G[j * nc + i2];
                    sh->H[i][i2] = s;
                    sh->H[i2][i] = s;
                }
            if (cholesky(nc, &sh->H[0][0], MAXC)) return SINGULAR_GQG;
            sh->have_h = 1;
        }
        chol_solve(nc, &sh->H[0][0], MAXC, z);
        }
        for (int j = 0; j < N; j++) {
            double v = 0.0;
            for (int i = 0; i < nc; i++) v += G[j * nc + i] * z[i];
            tau[j] += v;
        }
        for (int kk = 1; kk < r; kk++)  /* F += V z */
            for (int x = 0; x < d; x++) {
                double v0 = 0.0, vk = 0.0;
                for (int b = 0; b < d; b++) {
                    v0 += C->Wi[0][x][b] * z[(kk - 1) * d + b];
                    vk += C->Wi[kk][x][b] * z[(kk - 1) * d + b];
                }
                F[x] -= v0;
                F[kk * d + x] += vk;
            }
    }
    /* F_I: W_k F_k - F_C / r for k = 2..r (distribution.internal_wrench_of) */
    double wf[MAXR][6], fc[6] = {0, 0, 0, 0, 0, 0};
    for (int a = 0; a < r; a++)
        for (int x = 0; x < d; x++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->W[a][x][b] * F[a * d + b];
            wf[a][x] = v;
            fc[x] += v;
        }
    double *internal = out + N + r * d;
    for (int kk = 1; kk < r; kk++)
        for (int x = 0; x < d; x++) internal[(kk - 1) * d + x] = wf[kk][x] - fc[x] / r;
    return OK;
}

/* one sample, P payloads: out[p] as id_size(method) */
static int inverse_dynamics(const Model *k, const double *objs, int P, const double *q, const double *dq,
                            const double *ddq, int method, const double *weights, const double *bounds, double *out)
{
    const int N = k->N, d = k->d;
    const Py_ssize_t L = id_size(k, method);
    for (int i = 0; i < N; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(ddq[i]))) return NON_FINITE;
    Chain C;
    chain_compute(k, objs, q, dq, &C, ARM_INVERSE);
    double tau_arm[MAXJ], lo[MAXJ], hi[MAXJ];
    for (int a = 0; a < k->r; a++) arm_torques(k->arm[a], &C.arm[a], ddq + k->off[a], tau_arm + k->off[a]);
    if (method == BOUNDED) envelope(k, dq, lo, hi);
    const BoundedArgs ba = {bounds, lo, hi};
    Shared sh;  /* G (and G^T Q G's factor) once for all payloads of the sample */
    sh.have_g = sh.have_h = 0;
    for (int p = 0; p < P; p++) {
        const double *obj = objs + PAYLOAD * p;
        if (p > 0) {  /* another payload: only the object's terms change */
            const double m = obj[0];
            double kw[3], h[6];
            congruence3(C.Rc, obj + 1, C.Kw);
            double M6[6][6];
            memset(M6, 0, sizeof M6);
            for (int x = 0; x < 3; x++) {
                M6[x][x] = m;
                for (int z = 0; z < 3; z++) M6[3 + x][3 + z] = C.Kw[3 * x + z];
                h[x] = -m * k->g[x];
            }
            mv3(C.Kw, C.omega, kw);
            cross3(C.omega, kw, h + 3);
            for (int x = 0; x < d; x++) {
                for (int z = 0; z < d; z++) C.Mc[x][z] = M6[k->rows[x]][k->rows[z]];
                C.hc[x] = h[k->rows[x]];
            }
        }
        double *o = out + L * p;
        double acc[6], y[6];
        object_motion(k, &C, ddq, acc, y);
        int rc = distribute(k, &C, obj, tau_arm, y, method, weights, &ba, &sh, o);
        if (rc) return rc;
        memcpy(o + y_offset(k, method), y, sizeof(double) * d);
        memcpy(o + y_offset(k, method) + d, acc, sizeof(double) * d);
        for (Py_ssize_t i = 0; i < L; i++)
            if (!isfinite(o[i])) return NON_FINITE;
    }
    return OK;
}

/* The closed-form DLCC (eq. 36) of the torques at two payload masses m_a != m_b, one sample after the other:
 * tau(m) = a + m b with b = (tau_b - tau_a) / (m_b - m_a), a = tau_a - m_a b (the distributions are affine in the
 * payload), against the envelope [lo, hi] at dq. Per joint and sample, the largest m with tau(m) <= hi and
 * tau(m) >= lo (b > eps: m <= (hi - a) / b; b < -eps: m <= (lo - a) / b) and the smallest m the other sides
 * allow (never below 0); |b| <= eps: a must already be inside. The same arithmetic, in the same order, as
 * capacity.affine_bounds, which is the reference. The running bounds of the samples seen so far: */
typedef struct {
    double upper, lower;           /* smallest upper bound (the capacity), largest lower bound (>= 0) */
    Py_ssize_t up_k, flat_k, bad_k; /* sample of the upper bound; first flat torque outside; first non-finite */
    int up_j, up_max, flat_j;      /* joint of the upper bound, 1 when its max side binds; joint of flat_k */
} Bounds;

static void bounds_start(Bounds *B)
{
    B->upper = INFINITY;
    B->lower = 0.0;
    B->up_k = 0;
    B->up_j = 0;
    B->up_max = 1;
    B->flat_k = B->bad_k = -1;
    B->flat_j = -1;
}

/* sample s: torques ta, tb (N each) at m_a, m_b, rates dq; -1 (and bad_k = s) at a non-finite a, b or envelope */
static int bounds_add(const Model *k, Bounds *B, Py_ssize_t s, const double *ta, const double *tb, const double *dq,
                      double m_a, double m_b, double eps)
{
    double lo[MAXJ], hi[MAXJ];
    envelope(k, dq, lo, hi);
    for (int j = 0; j < k->N; j++) {
        const double b = (tb[j] - ta[j]) / (m_b - m_a), a = ta[j] - m_a * b;
        if (!(isfinite(a) && isfinite(b) && isfinite(lo[j] + hi[j]))) {
            B->bad_k = s;
            return -1;
        }
        if (b > eps) {
            const double u = (hi[j] - a) / b, l = (lo[j] - a) / b;
            if (u < B->upper) { B->upper = u; B->up_k = s; B->up_j = j; B->up_max = 1; }
            if (l > B->lower) B->lower = l;
        } else if (b < -eps) {
            const double u = (lo[j] - a) / b, l = (hi[j] - a) / b;
            if (u < B->upper) { B->upper = u; B->up_k = s; B->up_j = j; B->up_max = 0; }
            if (l > B->lower) B->lower = l;
        } else if (B->flat_k < 0 && (a > hi[j] || a < lo[j])) {
            B->flat_k = s;
            B->flat_j = j;
        }
    }
    return 0;
}

/* out: [capacity (min upper), its sample, its joint, 1 when the max side binds there, minimum (max lower),
 *       first sample and joint with a flat torque outside (-1: none), first sample with a non-finite a, b or
 *       envelope (-1: none)] */
static void bounds_out(const Bounds *B, double *out)
{
    out[0] = B->upper;
    out[1] = (double)B->up_k;
    out[2] = B->up_j;
    out[3] = B->up_max;
    out[4] = B->lower;
    out[5] = (double)B->flat_k;
    out[6] = B->flat_j;
    out[7] = (double)B->bad_k;
}

/* the bounds of given torques: taus = inverse_dynamics' out of T samples at 2 payloads, L values per payload */
static void capacity_scan(const Model *k, Py_ssize_t T, const double *taus, Py_ssize_t L, const double *dq,
                          double m_a, double m_b, double eps, double *out)
{
    Bounds B;
    bounds_start(&B);
    for (Py_ssize_t s = 0; s < T; s++)
        if (bounds_add(k, &B, s, taus + s * 2 * L, taus + s * 2 * L + L, dq + s * k->N, m_a, m_b, eps)) break;
    bounds_out(&B, out);
}

/* the inverse dynamics at the 2 payloads objs (masses m_a, m_b) and their bounds, sample by sample: no
 * (T, 2, L) output is written (inverse_dynamics then capacity_scan, without the trajectory-sized buffer) */
#define ID_MAX (MAXJ + MAXR * 6 + MAXC + 12 + 1)  /* id_size of every method but PARTS */
static int capacity(const Model *k, const double *objs, Py_ssize_t T, const double *q, const double *dq,
                    const double *ddq, int method, const double *weights, const double *bounds, double m_a,
                    double m_b, double eps, double *out)
{
    const int N = k->N;
    const Py_ssize_t L = id_size(k, method);
    double taus[2 * ID_MAX];
    Bounds B;
    bounds_start(&B);
    for (Py_ssize_t s = 0; s < T; s++) {
        int rc = inverse_dynamics(k, objs, 2, q + s * N, dq + s * N, ddq + s * N, method, weights, bounds, taus);
        if (rc) return rc;
        if (bounds_add(k, &B, s, taus, taus + L, dq + s * N, m_a, m_b, eps)) break;
    }
    bounds_out(&B, out);
    return OK;
}

/* ------------------------------------------------------------------ control step (control.control_step) */

/* the reference sample: position 3, rotation 9 (row-major), twist 6, acceleration 6 (world frame, at C);
 * set: [max condition, kp 6, kd 6, bounded's settings 3, weights N]
 * out: [id output (id_size), ddq N, commanded acceleration 6, pose error 6, object position 3,
 *       object rotation 9, object twist 6, largest condition number, arm of the failing Jacobian] */
static int control_step(const Model *k, const double *obj, const double *q, const double *dq, const double *ref_p,
                        const double *ref_R, const double *ref_v, const double *ref_a, const double *set, int method,
                        double *out, double *warm)
{
    const double *kp = set + 1, *kd = set + 7, *bounds = set + 13, *weights = set + 16;
    const int N = k->N, r = k->r, d = k->d;
    const Py_ssize_t L = id_size(k, method);
    double *ddq = out + L, *acc = ddq + N, *err = acc + 6, *pos = err + 6, *rot = pos + 3, *vel = rot + 9,
           *cond = vel + 6;
    for (int i = 0; i < N; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]))) return NON_FINITE;
    Chain C;
    chain_compute(k, obj, q, dq, &C, ARM_INVERSE);
    const Arm *A0 = &C.arm[0];
    double t[3], Rt[9];
    for (int x = 0; x < 3; x++) pos[x] = A0->pe[x] + C.s[0][x];
    memcpy(rot, C.Rc, sizeof(double) * 9);
    cross3(C.omega, C.s[0], t);
    for (int x = 0; x < 3; x++) {
        vel[x] = A0->ve[x] + t[x];
        vel[3 + x] = C.omega[x];
        err[x] = ref_p[x] - pos[x];
    }
    for (int i = 0; i < 3; i++)  /* R_ref R^T */
        for (int j = 0; j < 3; j++)
            Rt[3 * i + j] = ref_R[3 * i] * rot[3 * j] + ref_R[3 * i + 1] * rot[3 * j + 1] + ref_R[3 * i + 2] * rot[3 * j + 2];
    rotation_log(Rt, err + 3);
    for (int x = 0; x < 6; x++) acc[x] = ref_a[x] + kd[x] * (ref_v[x] - vel[x]) + kp[x] * err[x];
    /* joint accelerations: J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m (minimum norm for redundant arms) */
    const double max_cond = set[0];
    cond[0] = 0.0;
    cond[1] = -1.0;
    for (int a = 0; a < r; a++) {
        const int n = C.arm[a].n;
        double c = condition_number_from(d, n, &C.Jr[a][0][0], MAXN, warm ? warm + WARM_SVD * a : NULL);
        if (!(c < max_cond)) {
            cond[0] = c;
            cond[1] = a;
            return SINGULAR_JACOBIAN;
        }
        if (c > cond[0]) cond[0] = c;
        double rhs[MAXN > 6 ? MAXN : 6];
        for (int x = 0; x < d; x++) {
            double v = -C.beta[a][x] - C.jdq[a][x];
            for (int b = 0; b < d; b++) v += C.W[a][b][x] * acc[k->rows[b]];
            rhs[x] = v;
        }
        double *dd = ddq + k->off[a];
        double Gm[MAXN][MAXN];
        if (n == d) {
            for (int x = 0; x < d; x++)
                for (int j = 0; j < n; j++) Gm[x][j] = C.Jr[a][x][j];
            if (lu_solve(n, &Gm[0][0], MAXN, rhs)) { cond[0] = INFINITY; cond[1] = a; return SINGULAR_JACOBIAN; }
            memcpy(dd, rhs, sizeof(double) * n);
        } else if (n > d) {  /* J^T (J J^T)^-1 rhs */
            for (int x = 0; x < d; x++)
                for (int z = 0; z < d; z++) {
                    double v = 0.0;
                    for (int j = 0; j < n; j++) v += C.Jr[a][x][j] * C.Jr[a][z][j];
                    Gm[x][z] = v;
                }
            if (cholesky(d, &Gm[0][0], MAXN)) { cond[0] = INFINITY; cond[1] = a; return SINGULAR_JACOBIAN; }
            chol_solve(d, &Gm[0][0], MAXN, rhs);
            for (int j = 0; j < n; j++) {
                double v = 0.0;
                for (int x = 0; x < d; x++) v += C.Jr[a][x][j] * rhs[x];
                dd[j] = v;
            }
        } else {  /* (J^T J)^-1 J^T rhs */
            double b2[MAXN];
            for (int i = 0; i < n; i++) {
                double v = 0.0;
                for (int x = 0; x < d; x++) v += C.Jr[a][x][i] * rhs[x];
                b2[i] = v;
                for (int j = 0; j < n; j++) {
                    double u = 0.0;
                    for (int x = 0; x < d; x++) u += C.Jr[a][x][i] * C.Jr[a][x][j];
                    Gm[i][j] = u;
                }
            }
            if (cholesky(n, &Gm[0][0], MAXN)) { cond[0] = INFINITY; cond[1] = a; return SINGULAR_JACOBIAN; }
            chol_solve(n, &Gm[0][0], MAXN, b2);
            memcpy(dd, b2, sizeof(double) * n);
        }
    }
    double tau_arm[MAXJ];
    for (int a = 0; a < r; a++) arm_torques(k->arm[a], &C.arm[a], ddq + k->off[a], tau_arm + k->off[a]);
    double acc_obj[6], y[6];
    object_motion(k, &C, ddq, acc_obj, y);
    double lo[MAXJ], hi[MAXJ];
    if (method == BOUNDED) envelope(k, dq, lo, hi);
    const BoundedArgs ba = {bounds, lo, hi};
    Shared sh;
    sh.have_g = sh.have_h = 0;
    int rc = distribute(k, &C, obj, tau_arm, y, method, weights, &ba, &sh, out);
    if (rc) return rc;
    memcpy(out + y_offset(k, method), y, sizeof(double) * d);
    memcpy(out + y_offset(k, method) + d, acc_obj, sizeof(double) * d);
    for (Py_ssize_t i = 0; i < L + N; i++)
        if (!isfinite(out[i])) return NON_FINITE;
    return OK;
}

/* max |loop residual| over arms and task rows (kinematics.loop_closure_error): [dp; log(R_m R_1^T)] */
static double loop_error(const Model *k, const double *q)
{
    double zeros[MAXJ] = {0};
    double p0[3], R0[9], worst = 0.0;
    Arm A;
    for (int a = 0; a < k->r; a++) {
        arm_compute(k->arm[a], q + k->off[a], zeros, k->g, &A, 0);
        double s[3], p[3], R[9];
        mv3(A.Re, k->arm[a] + 25, s);
        for (int x = 0; x < 3; x++) p[x] = A.pe[x] + s[x];
        mm3(A.Re, k->arm[a] + 28, R);
        if (a == 0) {
            memcpy(p0, p, sizeof p0);
            memcpy(R0, R, sizeof R0);
            continue;
        }
        double res[6], rel[9];
        for (int x = 0; x < 3; x++) res[x] = p[x] - p0[x];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) rel[3 * i + j] = R[3 * i] * R0[3 * j] + R[3 * i + 1] * R0[3 * j + 1] + R[3 * i + 2] * R0[3 * j + 2];
        rotation_log(rel, res + 3);
        for (int x = 0; x < k->d; x++) {
            double e = fabs(res[k->rows[x]]);
            if (!(e <= worst)) worst = e;  /* NaN propagates */
        }
    }
    return worst;
}

/* ------------------------------------------------------------------ Python glue */

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static int get_buffer(PyObject *obj, Buf *b, Py_ssize_t want, int writable, const char *what)
{
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || (b->view.format && strcmp(b->view.format, "d") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 buffer", what);
        return -1;
    }
    if (want >= 0 && b->view.len / 8 != want) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, want, b->view.len / 8);
        return -1;
    }
    return 0;
}

static Py_ssize_t nvalues(const Buf *b) { return b->view.len / 8; }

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
    case SINGULAR_GQG: PyErr_SetString(PyExc_ArithmeticError, "singular:G^T Q G (optimal distribution)"); break;
    case SINGULAR_INERTIAL: PyErr_SetString(PyExc_ArithmeticError, "singular:W M* W^T (inertial split)"); break;
    case NON_FINITE: PyErr_SetString(PyExc_ArithmeticError, "nonfinite:value in the closed-chain kernel"); break;
    default: PyErr_SetString(PyExc_ValueError, "closed-chain kernel: constants and sizes disagree"); break;
    }
    return NULL;
}

/* args[0] = constants (unpacked into k); bufs zeroed */
static int open_call(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, const char *usage, Buf *b, int nbuf,
                     Model *k)
{
    memset(b, 0, sizeof(Buf) * nbuf);
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "expected %s", usage);
        return -1;
    }
    if (get_buffer(args[0], &b[0], -1, 0, "consts") < 0) return -1;
    int rc = unpack(b[0].view.buf, nvalues(&b[0]), k);
    if (rc) {
        status_error(rc);
        return -1;
    }
    return 0;
}

static int get_int(PyObject *o, int lo, int hi, const char *what, int *out)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_ValueError, "%s: %ld out of range", what, v);
        return -1;
    }
    *out = (int)v;
    return 0;
}

/* batch size T of joint arrays of length T N */
static int samples(const Model *k, const Buf *b, const char *what, Py_ssize_t *T)
{
    Py_ssize_t len = nvalues(b);
    if (len == 0 || len % k->N) {
        PyErr_Format(PyExc_ValueError, "%s: expected a multiple of %d values, got %zd", what, k->N, len);
        return -1;
    }
    *T = len / k->N;
    return 0;
}

/* arm_terms(consts, arm, q_arm, dq_arm, out): out = [I_m n*n, Re_m n, J 6*n, Jdot qdot 6, p_e 3, R_e 9, twist 6] */
static PyObject *py_arm_terms(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    int a;
    if (open_call(args, nargs, 5, "arm_terms(consts, arm, q, dq, out)", b, 4, &k) < 0) goto done;
    if (get_int(args[1], 0, k.r - 1, "arm", &a) < 0) goto done;
    {
        const int n = k.n[a];
        if (get_buffer(args[2], &b[1], n, 0, "q") < 0 || get_buffer(args[3], &b[2], n, 0, "dq") < 0
            || get_buffer(args[4], &b[3], n * n + n + 6 * n + 24, 1, "out") < 0)
            goto done;
        Arm A;
        arm_compute(k.arm[a], b[1].view.buf, b[2].view.buf, k.g, &A, 1);
        double *o = b[3].view.buf;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) *o++ = A.M[i][j];
        for (int i = 0; i < n; i++) *o++ = A.re[i];
        for (int x = 0; x < 6; x++)
            for (int j = 0; j < n; j++) *o++ = A.J[x][j];
        for (int x = 0; x < 6; x++) *o++ = A.jdq[x];
        for (int x = 0; x < 3; x++) *o++ = A.pe[x];
        for (int x = 0; x < 9; x++) *o++ = A.Re[x];
        for (int x = 0; x < 6; x++) *o++ = A.ve[x];
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 4);
    return result;
}

/* forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out (r d)) */
static PyObject *py_forward_dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[7];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 7, "forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out)", b, 7, &k) < 0)
        goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[5], &b[5], k.N, 1, "ddq_out") < 0 || get_buffer(args[6], &b[6], k.r * k.d, 1, "wrenches_out") < 0)
        goto done;
    {
        int rc = OK;
        const double *q = b[2].view.buf, *dq = b[3].view.buf, *tau = b[4].view.buf;
        for (int i = 0; i < k.N; i++)
            if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(tau[i]))) rc = NON_FINITE;
        if (!rc) {
            Py_BEGIN_ALLOW_THREADS
            Chain C;
            chain_compute(&k, b[1].view.buf, q, dq, &C, 1);
            rc = forward_dynamics(&k, &C, tau, b[5].view.buf, b[6].view.buf);
            Py_END_ALLOW_THREADS
        }
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 7);
    return result;
}

/* rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out) -> violation of the new state */
static PyObject *py_rk4_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[7];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 8, "rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out)", b, 7, &k) < 0) goto done;
    double h = PyFloat_AsDouble(args[5]);
    if (h == -1.0 && PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[6], &b[5], k.N, 1, "q_out") < 0 || get_buffer(args[7], &b[6], k.N, 1, "dq_out") < 0)
        goto done;
    {
        double viol = 0.0;
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = rk4_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, h, b[5].view.buf, b[6].view.buf,
                      &viol);
        Py_END_ALLOW_THREADS
        if (rc) { status_error(rc); goto done; }
        result = PyFloat_FromDouble(viol);
    }
done:
    release(b, 7);
    return result;
}

/* plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info): plant_step above (trigger inf:
 * never project); info has PLANT_INFO values */
static PyObject *py_plant_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 11, "plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info)", b,
                  8, &k) < 0)
        goto done;
    const double h = PyFloat_AsDouble(args[5]), trigger = PyFloat_AsDouble(args[6]), tol = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[8], &b[5], k.N, 1, "q_out") < 0 || get_buffer(args[9], &b[6], k.N, 1, "dq_out") < 0
        || get_buffer(args[10], &b[7], PLANT_INFO, 1, "info") < 0)
        goto done;
    {
        /* one step is ~20-60 us: the GIL stays (see RELEASE_GIL_FROM) */
        int rc = plant_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, h, trigger, tol,
                            b[5].view.buf, b[6].view.buf, b[7].view.buf);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* project(consts, obj, q, dq, tolerance, q_out, dq_out) -> True when the loop closed: q_out, dq_out on the
 * constraint manifold (position by Gauss-Newton, rates in the metric of I~) */
static PyObject *py_project(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[6];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 7, "project(consts, obj, q, dq, tolerance, q_out, dq_out)", b, 6, &k) < 0) goto done;
    double tol = PyFloat_AsDouble(args[4]);
    if (tol == -1.0 && PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[5], &b[4], k.N, 1, "q_out") < 0
        || get_buffer(args[6], &b[5], k.N, 1, "dq_out") < 0)
        goto done;
    {
        double *qo = b[4].view.buf, *dqo = b[5].view.buf;
        memcpy(qo, b[2].view.buf, sizeof(double) * k.N);
        memcpy(dqo, b[3].view.buf, sizeof(double) * k.N);
        int closed, rc = OK;
        Py_BEGIN_ALLOW_THREADS
        closed = project_position(&k, b[1].view.buf, qo, tol, 20) == 0;
        if (closed) rc = project_velocity(&k, b[1].view.buf, qo, dqo);
        Py_END_ALLOW_THREADS
        if (rc) { status_error(rc); goto done; }
        result = PyBool_FromLong(closed);
    }
done:
    release(b, 6);
    return result;
}

/* violation(consts, q, dq) -> largest disagreement of the arms on the object's pose, and of Lambda dq */
static PyObject *py_violation(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[3];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 3, "violation(consts, q, dq)", b, 3, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0 || get_buffer(args[2], &b[2], k.N, 0, "dq") < 0) goto done;
    {
        const double zero_obj[PAYLOAD] = {0};
        Chain C;
        chain_compute(&k, zero_obj, b[1].view.buf, b[2].view.buf, &C, 0);
        result = PyFloat_FromDouble(violation(&k, &C, b[2].view.buf));
    }
done:
    release(b, 3);
    return result;
}

/* loop_error(consts, q) -> max |[dp; log(R_m R_1^T)]| over arms and task rows */
static PyObject *py_loop_error(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[2];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 2, "loop_error(consts, q)", b, 2, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0) goto done;
    result = PyFloat_FromDouble(loop_error(&k, b[1].view.buf));
done:
    release(b, 2);
    return result;
}

/* object_state(consts, q, dq, out): out = [position of C 3, rotation 9, twist [v_C; w] 6] through arm 1 */
static PyObject *py_object_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 4, "object_state(consts, q, dq, out)", b, 4, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0 || get_buffer(args[2], &b[2], k.N, 0, "dq") < 0
        || get_buffer(args[3], &b[3], 18, 1, "out") < 0)
        goto done;
    object_state(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 4);
    return result;
}

/* args[1..7] of inverse_dynamics and capacity: objs (P payloads), q, dq, ddq (T samples), method, weights, bounds
 * into b[1] objs, b[2] q, b[3] dq, b[4] ddq, b[5] weights, b[6] bounds */
static int id_arguments(const Model *k, PyObject *const *args, Buf *b, int *method, Py_ssize_t *T, Py_ssize_t *P)
{
    if (get_int(args[5], 0, 4, "method", method) < 0) return -1;
    if (get_buffer(args[1], &b[1], -1, 0, "objs") < 0 || get_buffer(args[2], &b[2], -1, 0, "q") < 0
        || samples(k, &b[2], "q", T) < 0 || get_buffer(args[3], &b[3], *T * k->N, 0, "dq") < 0
        || get_buffer(args[4], &b[4], *T * k->N, 0, "ddq") < 0 || get_buffer(args[6], &b[5], k->N, 0, "weights") < 0
        || get_buffer(args[7], &b[6], 3, 0, "bounds") < 0)
        return -1;
    *P = nvalues(&b[1]) / PAYLOAD;
    if (*P < 1 || *P * PAYLOAD != nvalues(&b[1])) {
        PyErr_SetString(PyExc_ValueError, "objs: expected 10 values per payload");
        return -1;
    }
    return 0;
}

/* inverse_dynamics(consts, objs (P payloads), q, dq, ddq (T N each), method, weights, bounds (3), out (T P L)) */
static PyObject *py_inverse_dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0, P = 0;
    if (open_call(args, nargs, 9, "inverse_dynamics(consts, objs, q, dq, ddq, method, weights, bounds, out)", b, 8,
                  &k) < 0
        || id_arguments(&k, args, b, &method, &T, &P) < 0)
        goto done;
    {
        const Py_ssize_t L = id_size(&k, method);
        if (get_buffer(args[8], &b[7], T * P * L, 1, "out") < 0) goto done;
        int rc = OK;
        const double *q = b[2].view.buf, *dq = b[3].view.buf, *ddq = b[4].view.buf;
        double *out = b[7].view.buf;
        /* the GIL is let go for batches only: a few-microsecond call gains nothing by it and, with another
         * thread runnable, would wait up to the interpreter's switch interval (5 ms) to get it back */
        PyThreadState *save = T * P >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        for (Py_ssize_t s = 0; s < T && !rc; s++)
            rc = inverse_dynamics(&k, b[1].view.buf, (int)P, q + s * k.N, dq + s * k.N, ddq + s * k.N, method,
                                  b[5].view.buf, b[6].view.buf, out + s * P * L);
        if (save) PyEval_RestoreThread(save);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* args[0..2] = m_a, m_b, eps of the capacity calls: two different finite masses, eps >= 0 */
static int get_masses(PyObject *const *args, const char *what, double *m_a, double *m_b, double *eps)
{
    *m_a = PyFloat_AsDouble(args[0]);
    *m_b = PyFloat_AsDouble(args[1]);
    *eps = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return -1;
    if (!(*m_b != *m_a) || !isfinite(*m_a) || !isfinite(*m_b) || !(*eps >= 0.0)) {
        PyErr_Format(PyExc_ValueError, "%s: two different finite masses and eps >= 0 expected", what);
        return -1;
    }
    return 0;
}

/* capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out): taus = inverse_dynamics' out of T samples at the
 * 2 payloads m_a, m_b; out (8) as capacity_scan above */
static PyObject *py_capacity_scan(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0;
    if (open_call(args, nargs, 8, "capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out)", b, 4, &k) < 0)
        goto done;
    if (get_int(args[2], 0, 4, "method", &method) < 0) goto done;
    double m_a, m_b, eps;
    if (get_masses(args + 4, "capacity_scan", &m_a, &m_b, &eps) < 0) goto done;
    const Py_ssize_t L = id_size(&k, method);
    if (get_buffer(args[3], &b[2], -1, 0, "dq") < 0 || samples(&k, &b[2], "dq", &T) < 0
        || get_buffer(args[1], &b[1], T * 2 * L, 0, "taus") < 0 || get_buffer(args[7], &b[3], 8, 1, "out") < 0)
        goto done;
    capacity_scan(&k, T, b[1].view.buf, L, b[2].view.buf, m_a, m_b, eps, b[3].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 4);
    return result;
}

/* capacity(consts, objs (2 payloads), q, dq, ddq (T N each), method, weights, bounds, m_a, m_b, eps, out (8)):
 * capacity() above; the GIL is let go for batches */
static PyObject *py_capacity(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0, P = 0;
    if (open_call(args, nargs, 12, "capacity(consts, objs, q, dq, ddq, method, weights, bounds, m_a, m_b, eps, out)", b,
                  8, &k) < 0
        || id_arguments(&k, args, b, &method, &T, &P) < 0)
        goto done;
    double m_a, m_b, eps;
    if (get_masses(args + 8, "capacity", &m_a, &m_b, &eps) < 0) goto done;
    if (P != 2 || method == PARTS) {
        PyErr_SetString(PyExc_ValueError, "capacity: two payloads and a method with torques (not parts) expected");
        goto done;
    }
    if (get_buffer(args[11], &b[7], 8, 1, "out") < 0) goto done;
    {
        PyThreadState *save = 2 * T >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        int rc = capacity(&k, b[1].view.buf, T, b[2].view.buf, b[3].view.buf, b[4].view.buf, method, b[5].view.buf,
                          b[6].view.buf, m_a, m_b, eps, b[7].view.buf);
        if (save) PyEval_RestoreThread(save);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* control_step(consts, obj, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, settings, method, out
 *              [, warm]) -> status; warm (WARM_SVD r values, zeros at first, owned by one caller) keeps the
 * Jacobians' last singular vectors so the next call's Jacobi SVD starts from them (2-3 sweeps, not 5-8)
 * -> status (0, 5 singular J, 6 singular G^T Q G); settings = [max condition, kp 6, kd 6, bounded's 3, weights N] */
static PyObject *py_control_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[11];
    Model k;
    PyObject *result = NULL;
    int method;
    if (open_call(args, nargs, nargs == 12 ? 12 : 11, "control_step(consts, obj, q, dq, ref_position, ref_rotation, "
                  "ref_twist, ref_acceleration, settings, method, out[, warm])", b, 11, &k) < 0)
        goto done;
    if (get_int(args[9], 0, 4, "method", &method) < 0) goto done;
    {
        const Py_ssize_t size = id_size(&k, method) + k.N + 6 + 6 + 3 + 9 + 6 + 2;
        if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
            || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], 3, 0, "ref_position") < 0
            || get_buffer(args[5], &b[5], 9, 0, "ref_rotation") < 0 || get_buffer(args[6], &b[6], 6, 0, "ref_twist") < 0
            || get_buffer(args[7], &b[7], 6, 0, "ref_acceleration") < 0
            || get_buffer(args[8], &b[8], 16 + k.N, 0, "settings") < 0 || get_buffer(args[10], &b[9], size, 1, "out") < 0)
            goto done;
        double *warm = NULL;
        if (nargs == 12) {
            if (get_buffer(args[11], &b[10], WARM_SVD * k.r, 1, "warm") < 0) goto done;
            warm = b[10].view.buf;
        }
        int rc;
        /* (keeps the GIL: one sample, microseconds; see inverse_dynamics) */
        rc = control_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, b[5].view.buf, b[6].view.buf,
                          b[7].view.buf, b[8].view.buf, method, b[9].view.buf, warm);
        if (rc == NON_FINITE || rc == SINGULAR_INERTIAL || rc == BAD_SIZES) { status_error(rc); goto done; }
        result = PyLong_FromLong(rc);
    }
done:
    release(b, 11);
    return result;
}

/* condition_number(matrix, rows, cols) -> 2-norm condition number */
static PyObject *py_condition_number(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[1];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    int rows, cols;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "condition_number(matrix, rows, cols)");
        return NULL;
    }
    if (get_int(args[1], 1, MAXN, "rows", &rows) < 0 || get_int(args[2], 1, MAXN, "cols", &cols) < 0) return NULL;
    if ((rows > 6 && cols > 6)) {
        PyErr_SetString(PyExc_ValueError, "condition_number: one side must be <= 6");
        return NULL;
    }
    if (get_buffer(args[0], &b[0], rows * cols, 0, "matrix") == 0)
        result = PyFloat_FromDouble(condition_number(rows, cols, b[0].view.buf, cols));
    release(b, 1);
    return result;
}

#define METHOD(name, doc) {#name, (PyCFunction)(void (*)(void))py_##name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    METHOD(arm_terms, "arm_terms(consts, arm, q, dq, out): I_m, Re_m, J, Jdot qdot, end-effector pose and twist"),
    METHOD(forward_dynamics, "forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out)"),
    METHOD(rk4_step, "rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out) -> violation of the new state"),
    METHOD(plant_step, "plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info): RK4 step, "
                       "projection when the violation exceeds trigger, the new state's largest rate and object state"),
    METHOD(violation, "violation(consts, q, dq) -> disagreement of the arms on the object's pose, and Lambda dq"),
    METHOD(project, "project(consts, obj, q, dq, tolerance, q_out, dq_out) -> True when the loop closed"),
    METHOD(loop_error, "loop_error(consts, q) -> largest loop-closure residual over the task rows"),
    METHOD(object_state, "object_state(consts, q, dq, out): object position, rotation and twist through arm 1"),
    METHOD(inverse_dynamics,
           "inverse_dynamics(consts, objs, q, dq, ddq, method, weights, bounds, out): T samples, P payloads"),
    METHOD(capacity, "capacity(consts, objs, q, dq, ddq, method, weights, bounds, m_a, m_b, eps, out): the inverse "
                     "dynamics at two payloads and their closed-form DLCC bounds, sample by sample"),
    METHOD(capacity_scan, "capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out): closed-form DLCC of "
                          "the torques at two payloads"),
    METHOD(control_step, "control_step(consts, obj, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, "
                         "settings, method, out) -> status"),
    METHOD(condition_number, "condition_number(matrix, rows, cols) -> 2-norm condition number"),
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_chain_kernel",
    "The compiled closed-chain kernel of every system (see coop_dynamics.kernel).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__chain_kernel(void) { return PyModule_Create(&module); }
