/* The inverse dynamics of the redundant closed chain with a choice of load distribution (eqs. 28-35;
 * load/distribution.py, load/bounded.py): zero_internal (f = W^+ Y), zero_internal_inertial (the object's
 * inertia split among the arms), optimal (min 1/2 tau^T Q tau by the null space of W: tau = tau_0 + G z),
 * bounded (the same within the envelopes and an internal-wrench box, qp.c) and parts (tau_0, f_0, G, V). */
#include "kernel.h"

/* G = J^T V (distribution.internal_wrench_map), rows of all joints, nc columns (row-major, ld nc) */
void internal_wrench_map(const Model *k, const Chain *C, double *G)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d;
    for (int i = 0; i < k->N * nc; i++) G[i] = 0.0;
    double g0[MAXN][6];  /* -J_1^T W_1^-1 */
    for (int j = 0; j < C->arm[0].n; j++)
        for (int a = 0; a < d; a++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->Jr[0][b][j] * C->Wi[0][b][a];
            g0[j][a] = -v;
        }
    for (int kk = 1; kk < r; kk++) {
        const int col = (kk - 1) * d;
        for (int j = 0; j < C->arm[0].n; j++)
            for (int a = 0; a < d; a++) G[j * nc + col + a] = g0[j][a];
        for (int j = 0; j < C->arm[kk].n; j++)
            for (int a = 0; a < d; a++) {
                double v = 0.0;
                for (int b = 0; b < d; b++) v += C->Jr[kk][b][j] * C->Wi[kk][b][a];
                G[(k->off[kk] + j) * nc + col + a] = v;
            }
    }
}

/* F = f_0 = W^+ Y = (1/r) [W_m^-1 Y]: each arm carries 1/r of the object's wrench, none squeezes it (eq. 30) */
static void split_evenly(const Model *k, const Chain *C, const double *y, double *F)
{
    const int r = k->r, d = k->d;
    for (int a = 0; a < r; a++)
        for (int x = 0; x < d; x++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->Wi[a][x][b] * y[b];
            F[a * d + x] = v / r;
        }
}

/* F = M* W^T (W M* W^T)^-1 Y with M* = M_C / r: the object's wrench split in proportion to its inertia
 * (distribution.zero_internal_inertial); no payload: F = 0 */
static int split_by_inertia(const Model *k, const Chain *C, const double *obj, const double *y, double *F)
{
    const int r = k->r, d = k->d;
    if (obj[PAYLOAD_MASS] <= 0.0) {
        for (int i = 0; i < r * d; i++) F[i] = 0.0;
        return OK;
    }
    double mwt[MAXR][6][6], A[6][6], xs[6];
    memset(A, 0, sizeof A);
    for (int a = 0; a < r; a++) {
        for (int x = 0; x < d; x++)
            for (int z = 0; z < d; z++) {
                double v = 0.0;
                for (int b = 0; b < d; b++) v += C->Mc[x][b] / r * C->W[a][z][b];
                mwt[a][x][z] = v;
            }
        for (int x = 0; x < d; x++)
            for (int z = 0; z < d; z++) {
                double v = 0.0;
                for (int b = 0; b < d; b++) v += C->W[a][x][b] * mwt[a][b][z];
                A[x][z] += v;
            }
    }
    memcpy(xs, y, sizeof(double) * d);
    if (lu_solve(d, &A[0][0], 6, xs)) return SINGULAR_INERTIAL;
    for (int a = 0; a < r; a++)
        for (int x = 0; x < d; x++) {
            double v = 0.0;
            for (int z = 0; z < d; z++) v += mwt[a][x][z] * xs[z];
            F[a * d + x] = v;
        }
    return OK;
}

/* tau = tau_arm + J^T F (eq. 28) */
static void joint_torques(const Model *k, const Chain *C, const double *tau_arm, const double *F, double *tau)
{
    const int d = k->d;
    for (int a = 0; a < k->r; a++)
        for (int j = 0; j < C->arm[a].n; j++) {
            double v = tau_arm[k->off[a] + j];
            for (int x = 0; x < d; x++) v += C->Jr[a][x][j] * F[a * d + x];
            tau[k->off[a] + j] = v;
        }
}

/* PARTS: [tau_0 = tau, f_0 = F (already there), G, V] with V's columns the internal wrench's grasp wrenches */
static void write_parts(const Model *k, const Chain *C, const double *G, double *out)
{
    const int N = k->N, r = k->r, d = k->d, nc = (r - 1) * d;
    const IdLayout l = id_layout(k, PARTS);
    double *V = out + l.V;
    memcpy(out + l.G, G, sizeof(double) * N * nc);
    for (int i = 0; i < r * d * nc; i++) V[i] = 0.0;
    for (int kk = 1; kk < r; kk++)
        for (int x = 0; x < d; x++)
            for (int b = 0; b < d; b++) {
                V[(0 * d + x) * nc + (kk - 1) * d + b] = -C->Wi[0][x][b];
                V[(kk * d + x) * nc + (kk - 1) * d + b] = C->Wi[kk][x][b];
            }
}

/* optimal: z = -(G^T Q G)^-1 G^T Q tau_0, the minimum of 1/2 tau^T Q tau over tau = tau_0 + G z (eqs. 32-35);
 * the factor of G^T Q G is kept in sh for the sample's other payloads */
static int optimal_z(int N, int nc, const double *G, const double *weights, const double *tau, Shared *sh, double *z)
{
    for (int i = 0; i < nc; i++) {
        double v = 0.0;
        for (int j = 0; j < N; j++) v += G[j * nc + i] * weights[j] * tau[j];
        z[i] = -v;
    }
    if (!sh->have_h) {
        for (int i = 0; i < nc; i++)
            for (int i2 = 0; i2 <= i; i2++) {
                double s = 0.0;
                for (int j = 0; j < N; j++) s += G[j * nc + i] * weights[j] * G[j * nc + i2];
                sh->H[i][i2] = s;
                sh->H[i2][i] = s;
            }
        if (cholesky(nc, &sh->H[0][0], MAXC)) return SINGULAR_GQG;
        sh->have_h = 1;
    }
    chol_solve(nc, &sh->H[0][0], MAXC, z);
    return OK;
}

/* bounded: z of the least-distance QP (qp.c) within the box of ba->bounds and, if asked, the envelope;
 * *feasible = whether the envelope could be kept */
static int bounded_internal(const Model *k, const double *G, const double *weights, const BoundedArgs *ba,
                            const double *tau, double *z, int *feasible)
{
    const int nc = (k->r - 1) * k->d;
    double zb[MAXC];
    for (int i = 0; i < nc; i++) {
        double bnd = k->rows[i % k->d] < 3 ? ba->bounds[0] : ba->bounds[1];
        zb[i] = isnan(bnd) ? INFINITY : bnd;
    }
    *feasible = 1;
    return bounded_z(k->N, nc, G, tau, weights, ba->lo, ba->hi, zb, ba->bounds[2] != 0.0, z, feasible);
}

/* tau += G z, F += V z: the internal wrench z added to the torques and the grasp wrenches */
static void add_internal(const Model *k, const Chain *C, const double *G, const double *z, double *tau, double *F)
{
    const int r = k->r, d = k->d, nc = (r - 1) * d;
    for (int j = 0; j < k->N; j++) {
        double v = 0.0;
        for (int i = 0; i < nc; i++) v += G[j * nc + i] * z[i];
        tau[j] += v;
    }
    for (int kk = 1; kk < r; kk++)
        for (int x = 0; x < d; x++) {
            double v0 = 0.0, vk = 0.0;
            for (int b = 0; b < d; b++) {
                v0 += C->Wi[0][x][b] * z[(kk - 1) * d + b];
                vk += C->Wi[kk][x][b] * z[(kk - 1) * d + b];
            }
            F[x] -= v0;
            F[kk * d + x] += vk;
        }
}

/* F_I: W_k F_k - F_C / r for k = 2..r (distribution.internal_wrench_of) */
static void internal_wrench(const Model *k, const Chain *C, const double *F, double *internal)
{
    const int r = k->r, d = k->d;
    double wf[MAXR][6], fc[6] = {0, 0, 0, 0, 0, 0};
    for (int a = 0; a < r; a++)
        for (int x = 0; x < d; x++) {
            double v = 0.0;
            for (int b = 0; b < d; b++) v += C->W[a][x][b] * F[a * d + b];
            wf[a][x] = v;
            fc[x] += v;
        }
    for (int kk = 1; kk < r; kk++)
        for (int x = 0; x < d; x++) internal[(kk - 1) * d + x] = wf[kk][x] - fc[x] / r;
}

/* The torques and wrenches of a method for the arm torques I_m ddq_m - Re_m and the object's wrench y
 * (distribution.distribute), into out as id_layout(method) (Y and acc excepted: the caller's) */
int distribute(const Model *k, const Chain *C, const double *obj, const double *tau_arm, const double *y,
               int method, const double *weights, const BoundedArgs *ba, Shared *sh, double *out)
{
    const IdLayout l = id_layout(k, method);
    double *tau = out + (method == PARTS ? l.tau0 : l.tau), *F = out + (method == PARTS ? l.f0 : l.wrenches);
    int rc = OK;
    split_evenly(k, C, y, F);
    if (method == ZERO_INTERNAL_INERTIAL && (rc = split_by_inertia(k, C, obj, y, F))) return rc;
    joint_torques(k, C, tau_arm, F, tau);
    if (method == ZERO_INTERNAL || method == ZERO_INTERNAL_INERTIAL) {
        internal_wrench(k, C, F, out + l.internal);
        return OK;
    }
    if (!sh->have_g) {  /* optimal, bounded, parts: the internal-wrench map G */
        internal_wrench_map(k, C, sh->G);
        sh->have_g = 1;
    }
    if (method == PARTS) {
        write_parts(k, C, sh->G, out);
        return OK;
    }
    double z[MAXC];
    if (method == BOUNDED) {
        int feasible;
        if ((rc = bounded_internal(k, sh->G, weights, ba, tau, z, &feasible))) return rc;
        out[l.feasible] = feasible;
    } else if ((rc = optimal_z(k->N, (k->r - 1) * k->d, sh->G, weights, tau, sh, z))) {
        return rc;
    }
    add_internal(k, C, sh->G, z, tau, F);
    internal_wrench(k, C, F, out + l.internal);
    return OK;
}

/* one sample, P payloads: out[p] as id_layout(method) */
int inverse_dynamics(const Model *k, const double *objs, int P, const double *q, const double *dq,
                     const double *ddq, int method, const double *weights, const double *bounds, double *out)
{
    const int N = k->N, d = k->d;
    const IdLayout l = id_layout(k, method);
    for (int i = 0; i < N; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(ddq[i]))) return NON_FINITE;
    Chain C;
    chain_compute(k, objs, q, dq, &C, ARM_INVERSE);
    double tau_arm[MAXJ], lo[MAXJ], hi[MAXJ];
    for (int a = 0; a < k->r; a++) arm_torques(k->arm[a], &C.arm[a], ddq + k->off[a], tau_arm + k->off[a]);
    if (method == BOUNDED) envelope(k, dq, lo, hi);
    const BoundedArgs ba = {bounds, lo, hi};
    Shared sh;  /* G (and G^T Q G's factor) once for all payloads of the sample */
    sh.have_g = sh.have_h = 0;
    for (int p = 0; p < P; p++) {
        const double *obj = objs + PAYLOAD * p;
        if (p > 0) object_terms(k, obj, &C);  /* another payload: only the object's terms change */
        double *o = out + l.size * p;
        double acc[6], y[6];
        object_motion(k, &C, ddq, acc, y);
        int rc = distribute(k, &C, obj, tau_arm, y, method, weights, &ba, &sh, o);
        if (rc) return rc;
        memcpy(o + l.Y, y, sizeof(double) * d);
        memcpy(o + l.acc, acc, sizeof(double) * d);
        for (Index i = 0; i < l.size; i++)
            if (!isfinite(o[i])) return NON_FINITE;
    }
    return OK;
}
