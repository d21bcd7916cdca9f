/* The closed chain at one sample (closed_chain.chain_terms): the grasp matrices W_m, W_m^-1 (eqs. 1-8) and the
 * object's Newton-Euler terms (eqs. 11-13), reduced to the task rows; the object's state through arm 1 (eq. 13);
 * the loop-closure residual and the constraint violation. */
#include "kernel.h"

/* the object's terms (object_dynamics) for the payload obj at the rotation C->Rc and angular velocity C->omega:
 * diag(m I, R K R^T) and [-m g; w x K w], reduced to the task rows */
void object_terms(const Model *k, const double *obj, Chain *C)
{
    const int d = k->d;
    const double m = obj[PAYLOAD_MASS];
    congruence3(C->Rc, obj + PAYLOAD_INERTIA, C->Kw);
    double M6[6][6], h6[6], kw[3];
    memset(M6, 0, sizeof M6);
    for (int x = 0; x < 3; x++) {
        M6[x][x] = m;
        for (int y = 0; y < 3; y++) M6[3 + x][3 + y] = C->Kw[3 * x + y];
        h6[x] = -m * k->g[x];
    }
    mv3(C->Kw, C->omega, kw);
    cross3(C->omega, kw, h6 + 3);
    for (int x = 0; x < d; x++) {
        for (int y = 0; y < d; y++) C->Mc[x][y] = M6[k->rows[x]][k->rows[y]];
        C->hc[x] = h6[k->rows[x]];
    }
}

/* Everything the closed chain needs at (q, dq) (closed_chain.chain_terms), reduced to the task rows. */
void chain_compute(const Model *k, const double *obj, const double *q, const double *dq, Chain *C, int terms)
{
    const int r = k->r, d = k->d;
    for (int a = 0; a < r; a++) arm_compute(k->arm[a], q + k->off[a], dq + k->off[a], k->g, &C->arm[a], terms);
    const double *w = C->arm[0].ve + 3;
    memcpy(C->omega, w, sizeof C->omega);
    mm3(C->arm[0].Re, k->arm[0] + ARM_GRASP_R, C->Rc);
    for (int a = 0; a < r; a++) {
        const Arm *A = &C->arm[a];
        const double *gp = k->arm[a] + ARM_GRASP_P;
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
    object_terms(k, obj, C);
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
void object_motion(const Model *k, const Chain *C, const double *ddq0, double *acc, double *y)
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

/* largest disagreement on the object's pose and of the velocity constraint (simulation.Integrator) */
double violation(const Model *k, const Chain *C, const double *dq)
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
        mm3(C->arm[kk].Re, k->arm[kk] + ARM_GRASP_R, Rk);
        for (int x = 0; x < 3; x++) {
            double e = fabs(C->arm[kk].pe[x] + C->s[kk][x] - p0[x]);
            if (e > worst) worst = e;
        }
        for (int x = 0; x < 9; x++)
            if (fabs(Rk[x] - R0[x]) > worst) worst = fabs(Rk[x] - R0[x]);
    }
    return worst;
}


/* loop residual [p_m - p_1; log(R_m R_1^T)] reduced to the task rows, (r-1) d values (kinematics.loop_closure_residual) */
void loop_residual(const Model *k, const Chain *C, double *res)
{
    double p0[3], R0[9];
    for (int x = 0; x < 3; x++) p0[x] = C->arm[0].pe[x] + C->s[0][x];
    for (int kk = 1; kk < k->r; kk++) {
        double Rk[9], rel[9], r6[6];
        mm3(C->arm[kk].Re, k->arm[kk] + ARM_GRASP_R, Rk);
        mm3(C->arm[0].Re, k->arm[0] + ARM_GRASP_R, R0);
        for (int x = 0; x < 3; x++) r6[x] = C->arm[kk].pe[x] + C->s[kk][x] - p0[x];
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) rel[3 * i + j] = Rk[3 * i] * R0[3 * j] + Rk[3 * i + 1] * R0[3 * j + 1] + Rk[3 * i + 2] * R0[3 * j + 2];
        rotation_log(rel, r6 + 3);
        for (int x = 0; x < k->d; x++) res[(kk - 1) * k->d + x] = r6[k->rows[x]];
    }
}

/* the object's state through arm 1 (eq. 13): out = [position of C 3, rotation 9, twist [v_C; w] 6] */
void object_state(const Model *k, const double *q, const double *dq, double *o)
{
    Arm A;
    arm_compute(k->arm[0], q, dq, k->g, &A, ARM_KINEMATICS);
    double s[3], t[3];
    mv3(A.Re, k->arm[0] + ARM_GRASP_P, s);
    for (int x = 0; x < 3; x++) o[x] = A.pe[x] + s[x];
    mm3(A.Re, k->arm[0] + ARM_GRASP_R, o + 3);
    cross3(A.ve + 3, s, t);
    for (int x = 0; x < 3; x++) {
        o[12 + x] = A.ve[x] + t[x];
        o[15 + x] = A.ve[3 + x];
    }
}

/* max |loop residual| over arms and task rows (kinematics.loop_closure_error): [dp; log(R_m R_1^T)] */
double loop_error(const Model *k, const double *q)
{
    double zeros[MAXJ] = {0};
    double p0[3], R0[9], worst = 0.0;
    Arm A;
    for (int a = 0; a < k->r; a++) {
        arm_compute(k->arm[a], q + k->off[a], zeros, k->g, &A, ARM_KINEMATICS);
        double s[3], p[3], R[9];
        mv3(A.Re, k->arm[a] + ARM_GRASP_P, s);
        for (int x = 0; x < 3; x++) p[x] = A.pe[x] + s[x];
        mm3(A.Re, k->arm[a] + ARM_GRASP_R, R);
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
