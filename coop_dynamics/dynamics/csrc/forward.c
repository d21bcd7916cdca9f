/* The closed-chain forward dynamics (eqs. 20-27; closed_chain.forward_dynamics): the object merged into arm 1,
 * the merged model's block-diagonal inertia I~ factored arm by arm, and the grasp constraints Lambda ddq = gamma
 * by the Schur complement of I~ (constrained, which the velocity projection shares). */
#include "kernel.h"

/* The merged model's inertia I~ (closed_chain.merged_model: the object merged into arm 1, block diagonal over the
 * arms), factored block by block: I~_a = L_a L_a^T, with the reciprocals of the factors' diagonals */
int merged_inertia(const Model *k, const Chain *C, MergedInertia *I)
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
int constrained(const Model *k, const Chain *C, const MergedInertia *I, const double *x, const double *gam,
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
int forward_dynamics(const Model *k, const Chain *C, const double *tau, double *ddq, double *wrench)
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

