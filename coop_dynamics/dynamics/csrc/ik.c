/* The closed-chain inverse kinematics of an object path (dynamics/trajectory.py closed_chain_ik is the numpy
 * reference, the same steps in the same order): per sample and arm, the joints that put the end effector on its
 * grasp of the object pose, then the rates and accelerations from the grasp kinematics (eqs. 13-16):
 *
 *   target        R_e = R_C R_g^T, p_e = p_C - R_e p_g (the grasp offset p_g, R_g in the end-effector frame)
 *   predictor     q = q_{i-1} + dq_{i-1} h + ddq_{i-1} h^2 / 2, h = t_i - t_{i-1} (the first sample starts from
 *                 q_start): second order, so a redundant arm's null-space motion follows the resolved rates
 *                 dq = J^+ v to O(h^2) and (q, dq, ddq) stay each other's derivatives
 *   corrector     damped least squares on e = [p_e - p(q); log(R_e R(q)^T)] over the task rows:
 *                 q += J^T (J J^T + lambda^2 I)^-1 e, lambda adapted (Levenberg-Marquardt: a step that does
 *                 not lower |e| is refused and lambda grows tenfold; a kept one shrinks it tenfold), 0 (Newton)
 *                 once max|e| <= 1e-6, until max|e| <= tolerance
 *   singularity   cond(J) < max_condition (the warm-started one-sided Jacobi SVD of linalg.c)
 *   rates         J dq = (W^T v)_rows, J ddq = (W^T a - beta - Jdot dq)_rows, beta = [w x (w x s); 0],
 *                 s = R_e p_g: dq the minimum-norm rate (least squares for a deficient arm) and ddq its time
 *                 derivative, which for a redundant arm adds (I - J^+ J) Jdot^T y (dq = J^T y) to the
 *                 minimum-norm acceleration
 *
 * Each arm's chain of samples depends on the object path and its own previous sample only. */
#include "kernel.h"

#define NEWTON_FROM 1e-6      /* pose error below which the corrector takes plain Newton steps */
#define IK_MIN_DAMPING 1e-6   /* lambda after a rejected Newton step */
#define IK_MAX_DAMPING 1e6    /* lambda beyond which the corrector gives up (every step rejected: stuck) */
#define IK_STATIONARY 1e-6    /* |J^T e| <= this |J|_F |e|: stopped at the closest pose (out of reach) */

/* e = [pt - p(q); log(Rt R(q)^T)] over the task rows of arm a at q (A from arm_kinematics at q); max|e| and |e|^2 */
static void pose_error(const Model *k, int a, const double *pt, const double *Rt, const double *q, Arm *A,
                       double *e, double *worst, double *sq)
{
    double e6[6], rel[9];
    arm_kinematics(k->arm[a], q, A);
    for (int x = 0; x < 3; x++) e6[x] = pt[x] - A->pe[x];
    mmt3(Rt, A->Re, rel);
    rotation_log(rel, e6 + 3);
    *worst = 0.0;
    *sq = 0.0;
    for (int x = 0; x < k->d; x++) {
        e[x] = e6[k->rows[x]];
        if (!(fabs(e[x]) <= *worst)) *worst = fabs(e[x]);  /* NaN propagates */
        *sq += e[x] * e[x];
    }
}

/* Damped least squares of one arm onto the end-effector pose (pt, Rt), Levenberg-Marquardt style: a step
 * J^T (J J^T + lambda^2 I)^-1 e is kept when it lowers |e|, else lambda grows tenfold and the step is tried
 * again from the same q; lambda shrinks tenfold after a kept step and is 0 (Newton) once max|e| <= NEWTON_FROM.
 * q in/out, A the kinematics at the final q. Returns OK, or IK_UNREACHABLE (stopped where J^T e ~ 0 with e != 0:
 * the arm stretched toward a pose out of its reach), IK_NO_CONVERGENCE (max_iterations steps otherwise).
 * *err the last max|e|, *iters the steps tried. */
static int arm_ik(const Model *k, int a, const double *pt, const double *Rt, const double *set, double *q, Arm *A,
                  double *err, int *iters)
{
    const int d = k->d, n = k->n[a], max_it = (int)set[IK_MAX_ITERATIONS];
    const double tol = set[IK_TOLERANCE];
    double lam = set[IK_DAMPING], e[6], worst, sq;
    pose_error(k, a, pt, Rt, q, A, e, &worst, &sq);
    int it = 0, rejected = 0;
    for (; it < max_it && worst > tol && isfinite(worst) && lam <= IK_MAX_DAMPING; it++) {
        double H[6][6], y[6], q_try[MAXN], e_try[6], worst_try, sq_try;
        const double lam2 = worst > NEWTON_FROM || rejected ? lam * lam : 0.0;
        for (int x = 0; x < d; x++) {
            const double *jx = A->J[k->rows[x]];
            for (int z = 0; z <= x; z++) {
                const double *jz = A->J[k->rows[z]];
                double v = 0.0;
                for (int j = 0; j < n; j++) v += jx[j] * jz[j];
                H[x][z] = H[z][x] = v;
            }
            H[x][x] += lam2;
            y[x] = e[x];
        }
        if (lu_solve(d, &H[0][0], 6, y)) {
            lam = lam > IK_MIN_DAMPING ? 10.0 * lam : IK_MIN_DAMPING;
            rejected = 1;
            continue;
        }
        for (int j = 0; j < n; j++) {
            double v = 0.0;
            for (int x = 0; x < d; x++) v += A->J[k->rows[x]][j] * y[x];
            q_try[j] = q[j] + v;
        }
        Arm T;
        pose_error(k, a, pt, Rt, q_try, &T, e_try, &worst_try, &sq_try);
        if (sq_try < sq || worst_try <= tol) {  /* kept */
            memcpy(q, q_try, sizeof(double) * n);
            memcpy(e, e_try, sizeof e);
            memcpy(A, &T, sizeof T);
            worst = worst_try;
            sq = sq_try;
            lam *= 0.1;
            rejected = 0;
        } else {
            lam = lam > IK_MIN_DAMPING ? 10.0 * lam : IK_MIN_DAMPING;
            rejected = 1;
        }
    }
    *err = worst;
    *iters = it;
    if (worst <= tol) return OK;
    double g2 = 0.0, j2 = 0.0;  /* |J^T e|^2 against |J|_F^2 |e|^2 */
    for (int x = 0; x < d; x++)
        for (int j = 0; j < n; j++) j2 += A->J[k->rows[x]][j] * A->J[k->rows[x]][j];
    for (int j = 0; j < n; j++) {
        double v = 0.0;
        for (int x = 0; x < d; x++) v += A->J[k->rows[x]][j] * e[x];
        g2 += v * v;
    }
    return isfinite(worst) && g2 <= IK_STATIONARY * IK_STATIONARY * j2 * sq ? IK_UNREACHABLE : IK_NO_CONVERGENCE;
}

/* u = Jdot_rows^T y for the arm at (q, dq) (A from arm_kinematics at q, then arm_bias at dq: the link angular
 * velocities w): column j of J-dot is [zdot_j x (p_e - p_j) + z_j x (pdot_e - pdot_j); zdot_j], zdot_j = w_{j-1} x z_j,
 * the joint origins' velocities pdot_j = pdot_{j-1} + w_{j-1} x (p_j - p_{j-1}) */
static void jacobian_dot_transpose(const Model *k, const Arm *A, const double *y, double *u)
{
    const int n = A->n;
    double pdot[MAXN][3], pedot[3], t[3];
    for (int x = 0; x < 3; x++) pdot[0][x] = 0.0;
    for (int j = 1; j < n; j++) {
        const double dd[3] = {A->p[j][0] - A->p[j - 1][0], A->p[j][1] - A->p[j - 1][1], A->p[j][2] - A->p[j - 1][2]};
        cross3(A->w[j - 1], dd, t);
        for (int x = 0; x < 3; x++) pdot[j][x] = pdot[j - 1][x] + t[x];
    }
    {
        const double dd[3] = {A->pe[0] - A->p[n - 1][0], A->pe[1] - A->p[n - 1][1], A->pe[2] - A->p[n - 1][2]};
        cross3(A->w[n - 1], dd, t);
        for (int x = 0; x < 3; x++) pedot[x] = pdot[n - 1][x] + t[x];
    }
    for (int j = 0; j < n; j++) {
        double zd[3] = {0.0, 0.0, 0.0}, col[6], u1[3], u2[3];
        if (j > 0) cross3(A->w[j - 1], A->z[j], zd);
        const double r[3] = {A->pe[0] - A->p[j][0], A->pe[1] - A->p[j][1], A->pe[2] - A->p[j][2]};
        const double rd[3] = {pedot[0] - pdot[j][0], pedot[1] - pdot[j][1], pedot[2] - pdot[j][2]};
        cross3(zd, r, u1);
        cross3(A->z[j], rd, u2);
        for (int x = 0; x < 3; x++) {
            col[x] = u1[x] + u2[x];
            col[3 + x] = zd[x];
        }
        double v = 0.0;
        for (int x = 0; x < k->d; x++) v += col[k->rows[x]] * y[x];
        u[j] = v;
    }
}

/* The arm's grasp kinematics at its solved q (A from arm_kinematics at q), eqs. 13-16: dq = J^+ (W^T v)_rows and
 * ddq its time derivative along the path, J^+ (W^T a - beta - Jdot dq)_rows + (I - J^+ J) Jdot^T y with
 * dq = J^T y: for a redundant arm the minimum-norm rate's derivative has a null-space part (0 when n <= d). */
static int arm_rates(const Model *k, int a, const double *v, const double *acc, Arm *A, double *dq, double *ddq)
{
    const int d = k->d, n = k->n[a];
    double s[3], ws[3], wws[3], rhs[6], t[3], J[6][MAXN];
    mv3(A->Re, k->arm[a] + ARM_GRASP_P, s);
    for (int x = 0; x < d; x++)
        for (int j = 0; j < n; j++) J[x][j] = A->J[k->rows[x]][j];
    /* W^T [v; w] = [v - w x s; w] */
    double ve[6];
    cross3(v + 3, s, t);
    for (int x = 0; x < 3; x++) {
        ve[x] = v[x] - t[x];
        ve[3 + x] = v[3 + x];
    }
    double y[6];
    for (int x = 0; x < d; x++) y[x] = rhs[x] = ve[k->rows[x]];
    if (solve_task_rows(d, n, &J[0][0], MAXN, rhs, dq)) return SINGULAR_JACOBIAN;
    const double zero_g[3] = {0.0, 0.0, 0.0};
    arm_bias(k->arm[a], dq, zero_g, A);  /* J-dot q-dot (kinematics.jacobian_dot_qdot), the links' w */
    cross3(v + 3, s, ws);
    cross3(v + 3, ws, wws);
    double ae[6];
    cross3(acc + 3, s, t);
    for (int x = 0; x < 3; x++) {
        ae[x] = acc[x] - t[x] - wws[x] - A->jdq[x];
        ae[3 + x] = acc[3 + x] - A->jdq[3 + x];
    }
    for (int x = 0; x < d; x++) rhs[x] = ae[k->rows[x]];
    if (solve_task_rows(d, n, &J[0][0], MAXN, rhs, ddq)) return SINGULAR_JACOBIAN;
    if (n > d) {  /* + (I - J^+ J) Jdot^T y, y = (J J^T)^-1 (W^T v)_rows */
        double H[6][6], u[MAXN], ju[6], corr[MAXN];
        for (int x = 0; x < d; x++)
            for (int z = 0; z < d; z++) {
                double h = 0.0;
                for (int j = 0; j < n; j++) h += J[x][j] * J[z][j];
                H[x][z] = h;
            }
        if (cholesky(d, &H[0][0], 6)) return SINGULAR_JACOBIAN;
        chol_solve(d, &H[0][0], 6, y);
        jacobian_dot_transpose(k, A, y, u);
        for (int x = 0; x < d; x++) {
            double h = 0.0;
            for (int j = 0; j < n; j++) h += J[x][j] * u[j];
            ju[x] = h;
        }
        if (solve_task_rows(d, n, &J[0][0], MAXN, ju, corr)) return SINGULAR_JACOBIAN;
        for (int j = 0; j < n; j++) ddq[j] += u[j] - corr[j];
    }
    return OK;
}

/* T samples of the object path: t (T), pos (T x 3), rot (T x 9), vel, acc (T x 6, [v_C; w], [a_C; dw], world);
 * settings IK_*; q, dq, ddq (T x N) out. info = [status, sample, arm, value (pose error or condition number),
 * iterations in all]; the samples before info[IK_SAMPLE] are written when the status is not OK. */
int closed_chain_ik(const Model *k, Index T, const double *t, const double *pos, const double *rot,
                    const double *vel, const double *acc, const double *q_start, const double *settings,
                    double *q, double *dq, double *ddq, double *info)
{
    const int N = k->N, r = k->r;
    double warm[MAXR][WARM_SVD];
    for (int a = 0; a < r; a++) warm[a][0] = 0.0;
    long iterations = 0;
    int rc = OK;
    Index i = 0;
    int arm = -1;
    double value = 0.0;
    for (; i < T && rc == OK; i++) {
        const double *P = pos + 3 * i, *R = rot + 9 * i, *v = vel + 6 * i, *ac = acc + 6 * i;
        for (int x = 0; x < 3; x++)
            if (!isfinite(P[x])) rc = NON_FINITE;
        for (int x = 0; x < 9; x++)
            if (!isfinite(R[x])) rc = NON_FINITE;
        for (int x = 0; x < 6; x++)
            if (!(isfinite(v[x]) && isfinite(ac[x]))) rc = NON_FINITE;
        if (!isfinite(t[i]) || (i > 0 && !isfinite(t[i] - t[i - 1]))) rc = NON_FINITE;
        if (rc) break;
        double *qi = q + (Index)N * i;
        const double h = i > 0 ? t[i] - t[i - 1] : 0.0;
        for (int j = 0; j < N; j++)  /* the predictor: second order along the path */
            qi[j] = i > 0 ? qi[j - N] + h * (dq[(Index)N * (i - 1) + j] + 0.5 * h * ddq[(Index)N * (i - 1) + j])
                          : q_start[j];
        for (int a = 0; a < r && rc == OK; a++) {
            const double *ac_ = k->arm[a];
            double Re[9], pe[3], u[3], err;
            int its;
            mmt3(R, ac_ + ARM_GRASP_R, Re);
            mv3(Re, ac_ + ARM_GRASP_P, u);
            for (int x = 0; x < 3; x++) pe[x] = P[x] - u[x];
            Arm A;
            rc = arm_ik(k, a, pe, Re, settings, qi + k->off[a], &A, &err, &its);
            iterations += its;
            if (rc) { arm = a; value = err; break; }
            double Jr[6][MAXN];
            for (int x = 0; x < k->d; x++)
                for (int j = 0; j < A.n; j++) Jr[x][j] = A.J[k->rows[x]][j];
            const double cn = condition_number_from(k->d, A.n, &Jr[0][0], MAXN, warm[a]);
            if (!(cn < settings[IK_MAX_COND])) { rc = SINGULAR_JACOBIAN; arm = a; value = cn; break; }
            rc = arm_rates(k, a, v, ac, &A, dq + (Index)N * i + k->off[a], ddq + (Index)N * i + k->off[a]);
            if (rc) { arm = a; value = INFINITY; break; }
        }
        if (rc) break;
        for (int j = 0; j < N; j++)
            if (!(isfinite(qi[j]) && isfinite(dq[(Index)N * i + j]) && isfinite(ddq[(Index)N * i + j]))) {
                rc = NON_FINITE;
                break;
            }
        if (rc) break;
    }
    info[IK_STATUS] = rc;
    info[IK_SAMPLE] = rc ? (double)i : -1.0;
    info[IK_ARM] = arm;
    info[IK_VALUE] = value;
    info[IK_ITERATIONS] = (double)iterations;
    return rc;
}
