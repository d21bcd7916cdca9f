/* Dense algebra that is not inline: the condition number by a one-sided Jacobi SVD, the rotation log, and the
 * minimum-norm solve of the task rows J x = rhs shared by the control step and the inverse kinematics. */
#include "kernel.h"

double condition_number_from(int rows, int cols, const double *a, int lda, double *warm)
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

double condition_number(int rows, int cols, const double *a, int lda)
{
    return condition_number_from(rows, cols, a, lda, NULL);
}

/* rotation vector of a rotation matrix (the reference's rotation_log, same branches) */
void rotation_log(const double *R, double *out)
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


/* x = the minimum-norm solution of J x = rhs for a d x n Jacobian J (row-major, leading dimension ldj): the
 * exact solution when n == d (LU), J^T (J J^T)^-1 rhs when n > d (a redundant arm), the least-squares
 * (J^T J)^-1 J^T rhs when n < d (trajectory._solve_rows, numpy's solve / pinv). rhs (d) is overwritten.
 * 0, or -1 when the matrix to factor is singular. */
int solve_task_rows(int d, int n, const double *J, int ldj, double *rhs, double *x)
{
    double Gm[MAXN][MAXN];
    if (n == d) {
        for (int r = 0; r < d; r++)
            for (int j = 0; j < n; j++) Gm[r][j] = J[r * ldj + j];
        if (lu_solve(n, &Gm[0][0], MAXN, rhs)) return -1;
        memcpy(x, rhs, sizeof(double) * n);
    } else if (n > d) {
        for (int r = 0; r < d; r++)
            for (int z = 0; z < d; z++) {
                double v = 0.0;
                for (int j = 0; j < n; j++) v += J[r * ldj + j] * J[z * ldj + j];
                Gm[r][z] = v;
            }
        if (cholesky(d, &Gm[0][0], MAXN)) return -1;
        chol_solve(d, &Gm[0][0], MAXN, rhs);
        for (int j = 0; j < n; j++) {
            double v = 0.0;
            for (int r = 0; r < d; r++) v += J[r * ldj + j] * rhs[r];
            x[j] = v;
        }
    } else {
        double b2[MAXN];
        for (int i = 0; i < n; i++) {
            double v = 0.0;
            for (int r = 0; r < d; r++) v += J[r * ldj + i] * rhs[r];
            b2[i] = v;
            for (int j = 0; j < n; j++) {
                double u = 0.0;
                for (int r = 0; r < d; r++) u += J[r * ldj + i] * J[r * ldj + j];
                Gm[i][j] = u;
            }
        }
        if (cholesky(n, &Gm[0][0], MAXN)) return -1;
        chol_solve(n, &Gm[0][0], MAXN, b2);
        memcpy(x, b2, sizeof(double) * n);
    }
    return 0;
}
