/*
 * Small dense helpers every family's inner loops use, inline (one translation unit per family would
 * otherwise call them across files): 3 x 3 rotations (Rodrigues, rotation about a joint axis, congruence),
 * Cholesky factor and substitutions, LU with partial pivoting. Row-major, leading dimension lda.
 * Included by kernel.h after the 3-vector helpers.
 */
#ifndef COOP_LINALG_H
#define COOP_LINALG_H

/* o = a b a^T */
static inline void congruence3(const double *a, const double *b, double *o)
{
    double t[9];
    mm3(a, b, t);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) o[3 * i + j] = t[3 * i] * a[3 * j] + t[3 * i + 1] * a[3 * j + 1] + t[3 * i + 2] * a[3 * j + 2];
}

/* Rodrigues: I + sin(q) K + (1 - cos(q)) K^2 for the unit axis k (the reference's axis_angle_matrix) */
static inline void axis_angle(const double *k, double q, double *o)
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
static inline void rotate_about_axis(const double *rf, const double *axis, double q, double *o, double *rq)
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
static inline int cholesky(int n, double *a, int lda)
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
static inline void chol_solve(int n, const double *l, int lda, double *b)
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
static inline void chol_inverse_diagonal(int n, const double *l, int lda, double *inv)
{
    for (int i = 0; i < n; i++) inv[i] = 1.0 / l[i * lda + i];
}

/* L y = b in place (forward substitution) */
static inline void chol_forward(int n, const double *l, int lda, const double *inv, double *b)
{
    for (int i = 0; i < n; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++) v -= l[i * lda + k] * b[k];
        b[i] = v * inv[i];
    }
}

/* L^T x = y in place (back substitution) */
static inline void chol_backward(int n, const double *l, int lda, const double *inv, double *b)
{
    for (int i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (int k = i + 1; k < n; k++) v -= l[k * lda + i] * b[k];
        b[i] = v * inv[i];
    }
}

/* LU with partial pivoting; solves a x = b (a destroyed, b overwritten); -1 when singular */
static inline int lu_solve(int n, double *a, int lda, double *b)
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

#endif
