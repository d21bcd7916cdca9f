/* Time stepping of the closed chain (simulation.Integrator): the projection onto the constraint manifold
 * (closed_chain.project_position / project_velocity), the classical RK4 step with the torques held, and the
 * plant's whole step. */
#include "kernel.h"

/* Close the loop (closed_chain.project_position): Gauss-Newton on the loop residual with minimum-norm
 * corrections dq = -G^T (G G^T)^-1 res, G = d(residual)/dq (closure_jacobian); 0, or -1 if it does not converge */
int project_position(const Model *k, const double *obj, double *q, double tol, int max_iterations)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d, n0 = k->n[0];
    const double zeros[MAXJ] = {0};
    double res[MAXC], norm = INFINITY;
    Chain C;
    for (int it = 0; it < max_iterations; it++) {
        chain_compute(k, obj, q, zeros, &C, ARM_KINEMATICS);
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
int project_velocity(const Model *k, const double *obj, const double *q, double *dq)
{
    Chain C;
    MergedInertia I;
    double f[MAXC], x[MAXJ];
    int rc;
    chain_compute(k, obj, q, dq, &C, ARM_FORWARD);
    if ((rc = merged_inertia(k, &C, &I))) return rc;
    memcpy(x, dq, sizeof(double) * k->N);
    return constrained(k, &C, &I, x, NULL, dq, f);
}

int rk4_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
             double *q_out, double *dq_out, double *viol)
{
    const int N = k->N;
    double k1[MAXJ], k2[MAXJ], k3[MAXJ], k4[MAXJ], q2[MAXJ], v2[MAXJ], q3[MAXJ], v3[MAXJ], q4[MAXJ], v4[MAXJ];
    Chain C;
    int rc;
    chain_compute(k, obj, q, dq, &C, ARM_FORWARD);
    if ((rc = forward_dynamics(k, &C, tau, k1, NULL))) return rc;
    for (int i = 0; i < N; i++) { q2[i] = q[i] + 0.5 * h * dq[i]; v2[i] = dq[i] + 0.5 * h * k1[i]; }
    chain_compute(k, obj, q2, v2, &C, ARM_FORWARD);
    if ((rc = forward_dynamics(k, &C, tau, k2, NULL))) return rc;
    for (int i = 0; i < N; i++) { q3[i] = q[i] + 0.5 * h * v2[i]; v3[i] = dq[i] + 0.5 * h * k2[i]; }
    chain_compute(k, obj, q3, v3, &C, ARM_FORWARD);
    if ((rc = forward_dynamics(k, &C, tau, k3, NULL))) return rc;
    for (int i = 0; i < N; i++) { q4[i] = q[i] + h * v3[i]; v4[i] = dq[i] + h * k3[i]; }
    chain_compute(k, obj, q4, v4, &C, ARM_FORWARD);
    if ((rc = forward_dynamics(k, &C, tau, k4, NULL))) return rc;
    for (int i = 0; i < N; i++) {
        q_out[i] = q[i] + h / 6.0 * (dq[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
        dq_out[i] = dq[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        if (!(isfinite(q_out[i]) && isfinite(dq_out[i]))) return NON_FINITE;
    }
    chain_compute(k, obj, q_out, dq_out, &C, ARM_KINEMATICS);
    *viol = violation(k, &C, dq_out);
    return OK;
}

/* One step of the plant (simulation.Integrator.step): rk4_step, then, when the new state's violation exceeds
 * trigger, the projection onto the constraint manifold (project_position to tol, project_velocity; as project()),
 * then what the plant publishes
 * of the new state. info = [violation after the RK4 step, 1 projected / 0 not needed / -1 Gauss-Newton did not
 * close (q_out, dq_out are then the RK4 step's), largest |dq_out|, object state 18 (as object_state)] */
int plant_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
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
