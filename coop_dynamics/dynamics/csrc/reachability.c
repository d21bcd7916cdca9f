/* Time-optimal path parameterisation by reachability analysis (TOPP-RA; Pham & Pham, "A new approach to
 * time-optimal path parameterization based on reachability analysis", IEEE T-RO 2018, eqs. 5-8 and
 * Theorem 2): one linearisation pass of load/reachability.py, which is the reference (its numpy twin:
 * point_rows, stage_lines, reach, backward, forward). The same arithmetic in the same order, so on one
 * machine both give the same bits (test/test_reachability_kernel.py holds them equal).
 *
 * On P grid points (S = P - 1 intervals) of a path with n joints, one pass at the linearisation profile x_bar:
 *   rows    per point and joint, the envelope's four rows P u + Q x <= R: the side that shrinks with speed by
 *           the tangent of sqrt(x) at x_bar, the side that grows by the chords of sqrt on 0, x_bar,
 *           ratio x_bar, X (point_rows); a fixed point (a prescribed end speed) by its exact constant
 *   lines   interval j's rows of both its ends in (x_j, x_j+1), u = (x_j+1 - x_j) / (2 Delta_j): a row with
 *           B != 0 is a line x' <= alpha + beta x (B > 0) or x' >= (B < 0), the rest bound x alone
 *           (stage_lines)
 *   passes  on an active set of lines, grown until the profile meets every line (reach): the backward pass
 *           of controllable sets K_j = [lo_j, hi_j] from K_S (Fourier-Motzkin elimination of x' against
 *           K_j+1, backward), the greedy forward pass x_j+1 = the largest reachable in K_j+1 (forward)
 * Line i of interval j is column i of row j of an S x L table (L = 8 n): columns [0, 4n) from point j,
 * [4n, 8n) from point j+1, each 4n as [tangent, chord 1, chord 2, chord 3] x joints, the numpy
 * concatenation's order (so the probes' ties break alike). The buffers' layouts are REACH_* in kernel.h. The
 * active lines are one S x L table of sides (1: an active upper line, -1: lower, 0: not), numpy's two masks in
 * one (after a pass no column is in both), updated in place from pass to pass. Scratch (~21 bytes per line:
 * the lines, their kinds, each interval's active columns) is on the stack up to REACH_STACK_BYTES (a pass of a
 * 100-interval grid of 14 joints: 240 KB; malloc'd pages of that size come back as fresh page faults at every
 * pass, ~6 us each on a VM), malloc'd above it. */
#include <stdlib.h>

#include "kernel.h"

/* one pass's tables */
typedef struct {
    Index P, S;
    int n, L;
    const double *env, *x_max, *x_bar, *fixed, *set;
    double *alpha, *beta;       /* S x L: the lines */
    signed char *kind;          /* S x L: 1 upper line (B > 0), -1 lower line (B < 0), 0 x alone */
    int *cols, *n_up, *n_dn;    /* S x L, S, S: each interval's active upper lines' columns from the front, its
                                 * lower lines' from the back */
    double *x_lo, *x_hi;        /* S: the x interval the x-only rows and the speed bound allow */
    double *A, *B, *C, *rows;   /* L each: one interval's rows A x + B x' <= C; 2 x 3 x 4n: two points' rows */
} Lines;

/* point_rows at point j (x_m = min(X_j, X_CAP)) into p, q, r (4n each) */
static void point_rows(Index P, int n, Index j, const double *env, double x_m, double x_bar, int fixed,
                       const double *set, double *p, double *q, double *r)
{
    const double *a = env + j * n, *b = env + (P + j) * n, *c = env + (2 * P + j) * n;
    const double *lim = env + (3 * P + j) * n, *kap = env + (4 * P + j) * n;
    const double ratio = set[REACH_CHORD_RATIO];
    double xb = x_bar < 0.0 ? 0.0 : x_bar;  /* np.clip(x_bar, 0, x_m) */
    if (xb > x_m) xb = x_m;
    const double floor_ = set[REACH_TANGENT_FLOOR] * x_m + 1e-300;
    const double xt = xb > floor_ ? xb : floor_, rt = sqrt(xt), sxb = sqrt(xb);
    const double slope_t = fixed ? 0.0 : 0.5 / rt, icpt_t = fixed ? sxb : 0.5 * rt;
    double n1 = x_m / pow(ratio, 2.0);  /* (Python's CHORD_RATIO**2 is C's pow) */
    if (xt < n1) n1 = xt;
    const double n2 = n1 * ratio, node_lo[3] = {0.0, n1, n2}, node_hi[3] = {n1, n2, x_m};
    double g[3], h[3];
    for (int i = 0; i < 3; i++) {  /* the chord of sqrt on [node_lo, node_hi]: g x + h */
        const double rl = sqrt(node_lo[i]), rh = sqrt(node_hi[i]), gi = 1.0 / (rl + rh);
        g[i] = fixed ? 0.0 : gi;
        h[i] = fixed ? sxb : rl * rh * gi;
    }
    for (int k = 0; k < n; k++) {
        const double sig = kap[k] < 0.0 ? -1.0 : 1.0, w = fabs(kap[k]), ph = sig * a[k];
        p[k] = ph;  /* shrinking side: sig tau + w sqrt(x) <= limit, sqrt(x) by the tangent */
        q[k] = sig * b[k] + w * slope_t;
        r[k] = lim[k] - sig * c[k] - w * icpt_t;
        for (int i = 0; i < 3; i++) {  /* growing side: -sig tau - w sqrt(x) <= limit, sqrt(x) by a chord */
            p[(i + 1) * n + k] = -ph;
            q[(i + 1) * n + k] = -sig * b[k] - w * g[i];
            r[(i + 1) * n + k] = lim[k] + sig * c[k] + w * h[i];
        }
    }
}

/* the rows of point j into rows (P 4n, Q 4n, R 4n) */
static void rows_of(const Lines *ln, Index j, double *rows)
{
    const int n4 = 4 * ln->n;
    const double cap = ln->set[REACH_X_CAP], x_m = ln->x_max[j] < cap ? ln->x_max[j] : cap;
    point_rows(ln->P, ln->n, j, ln->env, x_m, ln->x_bar[j], ln->fixed[j] != 0.0, ln->set, rows, rows + n4,
               rows + 2 * n4);
}

/* stage_lines of every interval, the rows of its two points made as it goes */
static void stage_lines(Lines *ln, const double *delta)
{
    const int n4 = 4 * ln->n, L = ln->L;
    const double flat = ln->set[REACH_FLAT], cap = ln->set[REACH_X_CAP];
    double *A = ln->A, *B = ln->B, *C = ln->C, *row0 = ln->rows, *row1 = ln->rows + 3 * n4;
    rows_of(ln, 0, row0);
    for (Index j = 0; j < ln->S; j++) {
        rows_of(ln, j + 1, row1);
        const double hh = 0.5 / delta[j];
        const double *p0 = row0, *q0 = row0 + n4, *r0 = row0 + 2 * n4, *p1 = row1, *q1 = row1 + n4, *r1 = row1 + 2 * n4;
        double *alpha = ln->alpha + j * L, *beta = ln->beta + j * L;
        signed char *kind = ln->kind + j * L;
        for (int i = 0; i < n4; i++) {  /* u = (x' - x) / (2 Delta) at s_j and at s_j+1 */
            A[i] = q0[i] - p0[i] * hh;
            B[i] = p0[i] * hh;
            C[i] = r0[i];
            A[n4 + i] = -p1[i] * hh;
            B[n4 + i] = q1[i] + p1[i] * hh;
            C[n4 + i] = r1[i];
        }
        for (int i = 0; i < L; i++) {
            alpha[i] = C[i] / B[i];
            beta[i] = -A[i] / B[i];
        }
        double x_hi = ln->x_max[j] < cap ? ln->x_max[j] : cap, x_lo = 0.0;
        int empty = 0;
        for (int i = 0; i < L; i++) {
            const double scale = fabs(A[i]) + fabs(B[i]);
            kind[i] = B[i] > flat * scale ? 1 : B[i] < -flat * scale ? -1 : 0;
            if (kind[i]) continue;
            if (A[i] > 0.0) {  /* x-only rows A x <= C */
                const double bnd = C[i] / A[i];
                if (bnd < x_hi) x_hi = bnd;
            } else if (A[i] < 0.0) {
                const double bnd = C[i] / A[i];
                if (bnd > x_lo) x_lo = bnd;
            } else if (A[i] == 0.0 && C[i] < 0.0) {
                empty = 1;  /* 0 <= C broken */
            }
        }
        ln->x_hi[j] = x_hi;
        ln->x_lo[j] = empty ? INFINITY : x_lo;
        double *t = row0;
        row0 = row1;
        row1 = t;
    }
}

/* the probes of interval j (reach): for each x in xp, numpy's argmin over the upper lines' alpha + beta x and
 * argmax over the lower lines' (the other columns +inf / -inf: the first extreme, or the first NaN) made active
 * on their side */
static void probe(const Lines *ln, Index j, const double *xp, int count, double *act)
{
    const Index at = j * ln->L;
    const double *alpha = ln->alpha + at, *beta = ln->beta + at;
    const signed char *kind = ln->kind + at;
    int best[2][3], done[2][3];
    double bv[2][3];
    for (int side = 0; side < 2; side++)
        for (int k = 0; k < count; k++) {
            const int want = side ? -1 : 1;
            const double v = kind[0] == want ? alpha[0] + beta[0] * xp[k] : (side ? -INFINITY : INFINITY) + 0.0 * xp[k];
            best[side][k] = 0;
            bv[side][k] = v;
            done[side][k] = v != v;  /* (a NaN probe: every value NaN, the first wins) */
        }
    for (int i = 1; i < ln->L; i++) {  /* (a column of the other kind is +-inf: never strictly better) */
        if (!kind[i]) continue;
        const int side = kind[i] < 0;
        for (int k = 0; k < count; k++) {
            if (done[side][k]) continue;
            const double v = alpha[i] + beta[i] * xp[k];
            if (v != v) {
                best[side][k] = i;
                done[side][k] = 1;
            } else if (side ? v > bv[side][k] : v < bv[side][k]) {
                best[side][k] = i;
                bv[side][k] = v;
            }
        }
    }
    /* numpy's act_u[best] = True and act_l[best] = True; a column in both keeps the side of its kind below */
    for (int k = 0; k < count; k++) {
        const int u = best[0][k], d = best[1][k];
        act[at + u] = act[at + u] == -1.0 ? 2.0 : act[at + u] == 0.0 ? 1.0 : act[at + u];
        act[at + d] = act[at + d] == 1.0 ? 2.0 : act[at + d] == 0.0 ? -1.0 : act[at + d];
    }
}
/* backward: the controllable sets [lo_j, hi_j] from K_S = settings' REACH_END, x_0 also within REACH_START;
 * the interval where a set is empty, or -1. K_j: the x in [x_lo, x_hi] with some x' in K_j+1 between every
 * lower and every upper line (each line against L or H, each pair of lines against each other: Fourier-Motzkin
 * elimination of x'). Min and max only: the lines' order does not change a bit. */
static Index backward(const Lines *ln, const double *set, double *lo, double *hi)
{
    const double tol = set[REACH_EMPTY_TOLERANCE];
    lo[ln->S] = set[REACH_END];
    hi[ln->S] = set[REACH_END + 1];
    for (Index j = ln->S - 1; j >= 0; j--) {
        const double *alpha = ln->alpha + j * ln->L, *beta = ln->beta + j * ln->L;
        const int *up = ln->cols + j * ln->L, *dn = ln->cols + (j + 1) * ln->L - ln->n_dn[j], nu = ln->n_up[j],
                  nd = ln->n_dn[j];
        const double big_l = lo[j + 1], big_h = hi[j + 1];
        double low = ln->x_lo[j], h = ln->x_hi[j];
        if (low < 0.0) low = 0.0;
        for (int u = 0; u < nu; u++) {  /* some x' >= L under x' <= a + b x */
            const double a = alpha[up[u]], b = beta[up[u]];
            if (b > 0.0) {
                const double v = (big_l - a) / b;
                if (v > low) low = v;
            } else if (b < 0.0) {
                const double v = (big_l - a) / b;
                if (v < h) h = v;
            } else if (a < big_l) {
                return j;
            }
        }
        for (int d = 0; d < nd; d++) {  /* some x' <= H over x' >= a + b x */
            const double a = alpha[dn[d]], b = beta[dn[d]];
            if (b > 0.0) {
                const double v = (big_h - a) / b;
                if (v < h) h = v;
            } else if (b < 0.0) {
                const double v = (big_h - a) / b;
                if (v > low) low = v;
            } else if (a > big_h) {
                return j;
            }
            for (int u = 0; u < nu; u++) {  /* and below every upper line: (b - bu) x <= au - a */
                const double au = alpha[up[u]], dd = b - beta[up[u]];
                if (dd > 0.0) {
                    const double v = (au - a) / dd;
                    if (v < h) h = v;
                } else if (dd < 0.0) {
                    const double v = (au - a) / dd;
                    if (v > low) low = v;
                } else if (au < a) {
                    return j;
                }
            }
        }
        if (j == 0) {
            if (set[REACH_START] > low) low = set[REACH_START];
            if (set[REACH_START + 1] < h) h = set[REACH_START + 1];
        }
        if (!(low <= h)) {
            if (!(low - h <= tol * (1.0 + fabs(h)))) return j;  /* (rounding of a profile on its boundary) */
            low = h;
        }
        lo[j] = low;
        hi[j] = h;
    }
    return -1;
}

/* forward: the greedy profile x_0 = hi_0, then the largest x_j+1 in K_j+1 reachable from x_j (unclamped) */
static void forward(const Lines *ln, const double *set, const double *lo, const double *hi, double *x)
{
    const double tol = set[REACH_FORWARD_TOLERANCE];
    double xj = hi[0];
    x[0] = xj;
    for (Index j = 0; j < ln->S; j++) {
        const double *alpha = ln->alpha + j * ln->L, *beta = ln->beta + j * ln->L;
        const int *up = ln->cols + j * ln->L, *dn = ln->cols + (j + 1) * ln->L - ln->n_dn[j];
        double top = hi[j + 1], bottom = lo[j + 1];
        for (int u = 0; u < ln->n_up[j]; u++) {
            const double v = alpha[up[u]] + beta[up[u]] * xj;
            if (v < top) top = v;
        }
        for (int d = 0; d < ln->n_dn[j]; d++) {
            const double v = alpha[dn[d]] + beta[dn[d]] * xj;
            if (v > bottom) bottom = v;
        }
        if (top < bottom && top < bottom - tol * (1.0 + fabs(bottom)))
            xj = top;
        else
            xj = top > bottom ? top : bottom;
        x[j + 1] = xj;
    }
}

/* column i of interval j joins its active lines on side (1 upper, -1 lower) */
static void join(Lines *ln, Index j, int i, int side)
{
    if (side > 0)
        ln->cols[j * ln->L + ln->n_up[j]++] = i;
    else
        ln->cols[(j + 1) * ln->L - ++ln->n_dn[j]] = i;
}

/* reach: the probes' lines made active (only finite lines of their own kind stay), then the passes until the
 * profile meets every line; 1 when it does (x = the profile, clamped at 0), 0 after max_rounds, -1 - j at an
 * empty K_j */
static Index reach(Lines *ln, const double *hint, double *act, double *x, double *lo, double *hi, double *info)
{
    const Index S = ln->S;
    const int L = ln->L;
    const double cap = ln->set[REACH_X_CAP], row_tol = ln->set[REACH_ROW_TOLERANCE];
    for (Index j = 0; j < S; j++) {
        double xp[3] = {0.0, isfinite(ln->x_hi[j]) ? ln->x_hi[j] : 0.0, hint ? hint[j] : 0.0};
        for (int k = 0; k < 3; k++) {  /* np.clip(x, 0, X_CAP) */
            xp[k] = xp[k] < 0.0 ? 0.0 : xp[k];
            xp[k] = xp[k] > cap ? cap : xp[k];
        }
        probe(ln, j, xp, hint ? 3 : 2, act);
        ln->n_up[j] = ln->n_dn[j] = 0;
        for (int i = 0; i < L; i++) {
            const Index at = j * L + i;
            const int kind = ln->kind[at], on = act[at] == 2.0 || act[at] == kind;
            act[at] = kind && on && isfinite(ln->alpha[at]) ? kind : 0.0;
            if (act[at] != 0.0) join(ln, j, i, kind);
        }
    }
    const int rounds = (int)ln->set[REACH_MAX_ROUNDS];
    for (int round = 1; round <= rounds; round++) {
        info[REACH_ROUNDS] = round;
        const Index failed = backward(ln, ln->set, lo, hi);
        if (failed >= 0) return -1 - failed;
        forward(ln, ln->set, lo, hi, x);
        for (Index j = 0; j <= S; j++)
            if (x[j] < 0.0) x[j] = 0.0;
        int grown = 0;
        for (Index j = 0; j < S; j++) {  /* every inactive line the profile breaks joins */
            const double x0 = x[j], x1 = x[j + 1], tol = row_tol * (1.0 + x1), top = x1 - tol, bottom = x1 + tol;
            const double *alpha = ln->alpha + j * L, *beta = ln->beta + j * L, *a = act + j * L;
            const signed char *kind = ln->kind + j * L;
            for (int i = 0; i < L; i++) {
                const double v = alpha[i] + beta[i] * x0;
                if (a[i] == 0.0 && ((kind[i] == 1 && v < top) || (kind[i] == -1 && v > bottom))) {
                    act[j * L + i] = kind[i];
                    join(ln, j, i, kind[i]);
                    grown = 1;
                }
            }
        }
        if (!grown) return 1;
    }
    return 0;
}

static void run(Lines *ln, const double *delta, const double *hint, double *act, double *x, double *sets, double *info)
{
    double *lo = sets, *hi = sets + ln->P;
    for (Index j = 0; j < ln->P; j++) lo[j] = hi[j] = 0.0;
    stage_lines(ln, delta);
    info[REACH_FAILED] = -1.0;
    info[REACH_ROUNDS] = 0.0;
    const Index status = reach(ln, hint, act, x, lo, hi, info);
    if (status < 0) info[REACH_FAILED] = (double)(-1 - status);
    info[REACH_MET] = status == 1;
}

/* the pass's scratch in block (bytes of it: NULL to count them) */
static size_t carve(Lines *ln, char *block)
{
    const Index S = ln->S, L = ln->L;
    size_t at = 0;
#define TAKE(field, type, count) \
    do { if (block) ln->field = (type *)(block + at); at += sizeof(type) * (size_t)(count); } while (0)
    TAKE(alpha, double, S * L);
    TAKE(beta, double, S * L);
    TAKE(x_lo, double, S);
    TAKE(x_hi, double, S);
    TAKE(A, double, L);
    TAKE(B, double, L);
    TAKE(C, double, L);
    TAKE(rows, double, 3 * L);
    TAKE(cols, int, S * L);
    TAKE(n_up, int, S);
    TAKE(n_dn, int, S);
    TAKE(kind, signed char, S * L);
#undef TAKE
    return at;
}

int reach_pass(Index P, int n, const double *env, const double *x_max, const double *x_bar, const double *fixed,
               const double *delta, const double *hint, const double *set, double *act, double *x, double *sets,
               double *info)
{
    if (P < 2 || n < 1) return BAD_SIZES;
    Lines ln = {.P = P, .S = P - 1, .n = n, .L = 8 * n, .env = env, .x_max = x_max, .x_bar = x_bar, .fixed = fixed,
                .set = set};
    const size_t bytes = carve(&ln, NULL);
    if (bytes <= REACH_STACK_BYTES) {
        double stack[REACH_STACK_BYTES / sizeof(double)];  /* (the C stack: its pages stay mapped) */
        carve(&ln, (char *)stack);
        run(&ln, delta, hint, act, x, sets, info);
        return OK;
    }
    char *block = malloc(bytes);
    if (!block) return NO_MEMORY;
    carve(&ln, block);
    run(&ln, delta, hint, act, x, sets, info);
    free(block);
    return OK;
}
