/* One arm by the recursive Gibbs-Appell formulation (paper eqs. 9-10; the numpy twins are
 * model/kinematics.py arm_frames / propagate_motion and dynamics/gibbs_appell.py arm_dynamics), in passes:
 *
 *   arm_kinematics      base to tip: link rotations, joint origins and axes, COMs, the end effector's pose
 *                       and its Jacobian [z_j x (p_e - p_j); z_j]
 *   arm_twist           the end effector's twist J dq
 *   arm_bias            base to tip at ddq = 0: angular velocities and accelerations, COM accelerations,
 *                       gravity as an upward base acceleration; J-dot q-dot
 *   arm_world_inertias  the links' inertias in the world frame
 *   arm_gibbs_gradient  tip to base: the gradient of the Gibbs function S at ddq = 0 (Re_m = -dS/dddq), O(n)
 *   arm_gibbs_hessian   I_m = d^2 S / dddq^2 by composite bodies, O(n^2) (the forward dynamics needs it)
 *   arm_torques         the gradient at the actual ddq, I_m ddq - Re_m without I_m, O(n) (inverse dynamics)
 */
#include "kernel.h"

void arm_kinematics(const double *ac, const double *q, Arm *A)
{
    const int n = (int)ac[ARM_DOF];
    const double *links = ac + ARM_HEAD;
    A->n = n;
    double Rp[9], pp[3];
    memcpy(Rp, ac + ARM_BASE_R, sizeof Rp);
    memcpy(pp, ac + ARM_BASE_P, sizeof pp);
    for (int i = 0; i < n; i++) {
        const double *L = links + LINK * i;
        double t[3], Rf[9], Rq[9];
        mv3(Rp, L + LINK_ORIGIN_P, t);
        for (int x = 0; x < 3; x++) A->p[i][x] = pp[x] + t[x];
        mm3(Rp, L + LINK_ORIGIN_R, Rf);
        rotate_about_axis(Rf, L + LINK_AXIS, q[i], A->R[i], Rq);
        mv3(Rf, L + LINK_AXIS, A->z[i]);
        mv3(A->R[i], L + LINK_COM, t);
        for (int x = 0; x < 3; x++) A->c[i][x] = A->p[i][x] + t[x];
        memcpy(Rp, A->R[i], sizeof Rp);
        memcpy(pp, A->p[i], sizeof pp);
    }
    double t[3];
    mv3(Rp, ac + ARM_TOOL_P, t);
    for (int x = 0; x < 3; x++) A->pe[x] = pp[x] + t[x];
    mm3(Rp, ac + ARM_TOOL_R, A->Re);
    for (int j = 0; j < n; j++) {  /* [z_j x (p_e - p_j); z_j] */
        double r[3] = {A->pe[0] - A->p[j][0], A->pe[1] - A->p[j][1], A->pe[2] - A->p[j][2]}, v[3];
        cross3(A->z[j], r, v);
        for (int x = 0; x < 3; x++) {
            A->J[x][j] = v[x];
            A->J[3 + x][j] = A->z[j][x];
        }
    }
}

void arm_twist(Arm *A, const double *dq)
{
    for (int x = 0; x < 6; x++) A->ve[x] = 0.0;
    for (int j = 0; j < A->n; j++)
        for (int x = 0; x < 6; x++) A->ve[x] += A->J[x][j] * dq[j];
}

/* kinematics.propagate_motion at ddq = 0: the base accelerates upward by -g */
void arm_bias(const double *ac, const double *dq, const double *g, Arm *A)
{
    (void)ac;
    const int n = A->n;
    double (*w)[3] = A->w, (*al)[3] = A->al, (*acc)[3] = A->ac;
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
        for (int x = 0; x < 3; x++) acc[i][x] = ap[x] + t[x] + u[x];
        memcpy(wp, w[i], sizeof wp);
        memcpy(alp, al[i], sizeof alp);
    }
    double re_[3] = {A->pe[0] - A->p[n - 1][0], A->pe[1] - A->p[n - 1][1], A->pe[2] - A->p[n - 1][2]}, t[3], u[3];
    cross3(al[n - 1], re_, t);
    cross3(w[n - 1], re_, u);
    cross3(w[n - 1], u, u);
    for (int x = 0; x < 3; x++) {
        A->jdq[x] = ap[x] + t[x] + u[x] + g[x];  /* the base's -g moves every point alike */
        A->jdq[3 + x] = al[n - 1][x];
    }
}

void arm_world_inertias(const double *ac, Arm *A)
{
    const double *links = ac + ARM_HEAD;
    for (int i = 0; i < A->n; i++) congruence3(A->R[i], links + LINK * i + LINK_INERTIA, A->Iw[i]);
}

/* dS/dddq_j = z_j . sum_{i>=j} [n_i + (c_i - p_j) x f_i], f_i = m_i a_ci, n_i = I_i alpha_i + w_i x I_i w_i,
 * tip to base at ddq = 0; Re_m = -dS/dddq */
void arm_gibbs_gradient(const double *ac, Arm *A)
{
    const int n = A->n;
    const double *links = ac + ARM_HEAD;
    double F[3] = {0, 0, 0}, Nm[3] = {0, 0, 0};
    for (int i = n - 1; i >= 0; i--) {
        const double m = links[LINK * i + LINK_MASS];
        double f[3] = {m * A->ac[i][0], m * A->ac[i][1], m * A->ac[i][2]}, iw[3], ia[3], t[3];
        mv3(A->Iw[i], A->w[i], iw);
        mv3(A->Iw[i], A->al[i], ia);
        cross3(A->w[i], iw, t);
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
}

/* I_jk = z_j . (I_C z_k + (C - p_j) x m_C z_k x (C - p_k)) for j <= k, with the composite body of links k..n
 * (mass m_C, COM C, inertia I_C about C) */
void arm_gibbs_hessian(const double *ac, Arm *A)
{
    const int n = A->n;
    const double *links = ac + ARM_HEAD;
    double mC = 0.0, C[3] = {0, 0, 0}, IC[9] = {0};
    for (int k = n - 1; k >= 0; k--) {
        const double m = links[LINK * k + LINK_MASS];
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

/* One arm at (q, dq): the kinematics, twist and bias recursion, and with terms = ARM_FORWARD the Gibbs-Appell
 * terms I_m, Re_m (gibbs_appell.arm_dynamics), with ARM_INVERSE only the links' world inertias (what
 * arm_torques needs besides). */
void arm_compute(const double *ac, const double *q, const double *dq, const double *g, Arm *A, int terms)
{
    arm_kinematics(ac, q, A);
    arm_twist(A, dq);
    arm_bias(ac, dq, g, A);
    if (terms == ARM_KINEMATICS) return;
    arm_world_inertias(ac, A);
    if (terms == ARM_INVERSE) return;
    arm_gibbs_gradient(ac, A);
    arm_gibbs_hessian(ac, A);
}

void arm_torques(const double *ac, const Arm *A, const double *ddq, double *tau)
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
        const double m = links[LINK * i + LINK_MASS];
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

