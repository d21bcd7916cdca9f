/* The closed-form dynamic load carrying capacity (eq. 36; load/capacity.py affine_bounds is the reference):
 * the distributions' torques are affine in the payload mass, so two inverse dynamics per sample give every
 * joint's bounds on the mass against the motors' torque-speed envelope. */
#include "kernel.h"

/* The closed-form DLCC (eq. 36) of the torques at two payload masses m_a != m_b, one sample after the other:
 * tau(m) = a + m b with b = (tau_b - tau_a) / (m_b - m_a), a = tau_a - m_a b (the distributions are affine in the
 * payload), against the envelope [lo, hi] at dq. Per joint and sample, the largest m with tau(m) <= hi and
 * tau(m) >= lo (b > eps: m <= (hi - a) / b; b < -eps: m <= (lo - a) / b) and the smallest m the other sides
 * allow (never below 0); |b| <= eps: a must already be inside. The same arithmetic, in the same order, as
 * capacity.affine_bounds, which is the reference. The running bounds of the samples seen so far: */
typedef struct {
    double upper, lower;           /* smallest upper bound (the capacity), largest lower bound (>= 0) */
    Index up_k, flat_k, bad_k; /* sample of the upper bound; first flat torque outside; first non-finite */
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
static int bounds_add(const Model *k, Bounds *B, Index s, const double *ta, const double *tb, const double *dq,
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
void capacity_scan(const Model *k, Index T, const double *taus, Index L, const double *dq,
                          double m_a, double m_b, double eps, double *out)
{
    Bounds B;
    bounds_start(&B);
    for (Index s = 0; s < T; s++)
        if (bounds_add(k, &B, s, taus + s * 2 * L, taus + s * 2 * L + L, dq + s * k->N, m_a, m_b, eps)) break;
    bounds_out(&B, out);
}

/* the inverse dynamics at the 2 payloads objs (masses m_a, m_b) and their bounds, sample by sample: no
 * (T, 2, L) output is written (inverse_dynamics then capacity_scan, without the trajectory-sized buffer) */
#define ID_MAX (MAXJ + MAXR * 6 + MAXC + 12 + 1)  /* id_size of every method but PARTS */
int capacity(const Model *k, const double *objs, Index T, const double *q, const double *dq,
                    const double *ddq, int method, const double *weights, const double *bounds, double m_a,
                    double m_b, double eps, double *out)
{
    const int N = k->N;
    const Index L = id_layout(k, method).size;
    double taus[2 * ID_MAX];
    Bounds B;
    bounds_start(&B);
    for (Index s = 0; s < T; s++) {
        int rc = inverse_dynamics(k, objs, 2, q + s * N, dq + s * N, ddq + s * N, method, weights, bounds, taus);
        if (rc) return rc;
        if (bounds_add(k, &B, s, taus, taus + L, dq + s * N, m_a, m_b, eps)) break;
    }
    bounds_out(&B, out);
    return OK;
}
