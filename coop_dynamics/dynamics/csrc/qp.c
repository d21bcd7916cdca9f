/* bounded's least-distance QP (load/bounded.py): the internal wrench z of one sample minimising 1/2 tau^T Q tau
 * within the motor envelopes and an internal-wrench box, as a least-distance problem solved by Lawson-Hanson
 * NNLS (Solving Least Squares Problems, ch. 23). The constraint matrices are malloc'd (up to MAXQ x MAXC
 * values: too large for every thread's stack); a failed allocation is NO_MEMORY. */
#include <stdlib.h>

#include "kernel.h"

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
            memcpy(a[kcols], e + (Index)j * p, sizeof(double) * p);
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
    for (Index i = 0; i < (Index)p * m; i++)
        if (fabs(e[i]) > scale) scale = fabs(e[i]);
    const double tol = 10.0 * 2.220446049250313e-16 * (p > m ? p : m) * (scale > 0.0 ? scale : 1.0);
    for (int j = 0; j < m; j++) { u[j] = 0.0; passive[j] = 0; }
    for (int outer = 0; outer < 3 * m; outer++) {
        for (int i = 0; i < p; i++) {
            double v = f[i];
            for (int j = 0; j < m; j++) v -= e[(Index)j * p + i] * u[j];
            r[i] = v;
        }
        int t = -1;
        double best = tol;
        for (int j = 0; j < m; j++) {
            if (passive[j]) continue;
            double v = 0.0;
            for (int i = 0; i < p; i++) v += e[(Index)j * p + i] * r[i];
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
            ework[(Index)j * p + i] = -v;
        }
        ework[(Index)j * p + nz] = az[j] - b[j];
    }
    for (int i = 0; i < p; i++) f[i] = 0.0;
    f[nz] = 1.0;
    nnls(p, m, ework, f, u);
    for (int i = 0; i < p; i++) {
        double v = -f[i];
        for (int j = 0; j < m; j++) v += ework[(Index)j * p + i] * u[j];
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
int bounded_z(int N, int nz, const double *G, const double *tau0, const double *w, const double *lo,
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
    if (!A || !b || !ework) { free(A); free(b); free(ework); return NO_MEMORY; }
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
        least_distance_qp(nz, rinv, rtc, zfree, m - box_start, A + (Index)box_start * nz, b + box_start, z, ework);
    *feasible = ok;
    free(A);
    free(b);
    free(ework);
    return OK;
}
