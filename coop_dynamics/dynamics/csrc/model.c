/* The system's packed constants (kernel.h names every offset), the motors' envelope, and the layouts of the
 * outputs: the one place that says where each value of an output buffer is (the Python side asks for them). */
#include "kernel.h"

/* k from the constants c (len values): BAD_SIZES when they do not describe a system within the limits */
int unpack(const double *c, Index len, Model *k)
{
    if (len < HEADER) return BAD_SIZES;
    k->r = (int)c[HEAD_ARMS];
    k->d = (int)c[HEAD_TASK_DIM];
    if (k->r < 2 || k->r > MAXR || (k->d != 3 && k->d != 6)) return BAD_SIZES;
    for (int i = 0; i < 6; i++) k->rows[i] = (int)c[HEAD_ROWS + i];
    for (int i = 0; i < k->d; i++)
        if (k->rows[i] < 0 || k->rows[i] > 5) return BAD_SIZES;
    for (int x = 0; x < 3; x++) k->g[x] = c[HEAD_GRAVITY + x];
    Index at = HEADER;
    int off = 0;
    for (int a = 0; a < k->r; a++) {
        if (at >= len) return BAD_SIZES;
        int n = (int)c[at + ARM_DOF];
        if (n < 1 || n > MAXN) return BAD_SIZES;
        k->n[a] = n;
        k->off[a] = off;
        k->arm[a] = c + at;
        off += n;
        at += ARM_HEAD + (Index)LINK * n;
    }
    if (at != len) return BAD_SIZES;
    k->N = off;
    return OK;
}

/* the motors' torque-speed envelope at rates dq (capacity.torque_envelope, eq. 36):
 * tau_s - (tau_s / w_0) dq above, -tau_s - (tau_s / w_0) dq below */
void envelope(const Model *k, const double *dq, double *lo, double *hi)
{
    for (int a = 0; a < k->r; a++)
        for (int j = 0; j < k->n[a]; j++) {
            const double *L = k->arm[a] + ARM_HEAD + LINK * j;
            const double ts = L[LINK_STALL], slope = ts / L[LINK_NO_LOAD], v = dq[k->off[a] + j];
            lo[k->off[a] + j] = -ts - slope * v;
            hi[k->off[a] + j] = ts - slope * v;
        }
}

/* One sample and payload of inverse_dynamics: [tau N, grasp wrenches r d, internal (r-1) d, Y d, acc d], and
 * for BOUNDED one more value: 1 when the envelope could be kept, else 0; PARTS: [tau_0 N, f_0 r d, G N x nc,
 * V r d x nc, Y d, acc d] (tau = tau_0 + G z, F = f_0 + V z). */
IdLayout id_layout(const Model *k, int method)
{
    const Index N = k->N, rd = (Index)k->r * k->d, nc = (Index)(k->r - 1) * k->d, d = k->d;
    IdLayout l = {-1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 0};
    Index at;
    if (method == PARTS) {
        l.tau0 = 0;
        l.f0 = N;
        l.G = N + rd;
        l.V = l.G + N * nc;
        at = l.V + rd * nc;
    } else {
        l.tau = 0;
        l.wrenches = N;
        l.internal = N + rd;
        at = l.internal + nc;
    }
    l.Y = at;
    l.acc = at + d;
    at += 2 * d;
    if (method == BOUNDED) l.feasible = at++;
    l.size = at;
    return l;
}

/* control_step's output: the inverse dynamics' values (id_layout), then [ddq N, commanded acceleration 6,
 * pose error 6, object position 3, rotation 9, twist 6, largest condition number, arm of the failing Jacobian] */
ControlLayout control_layout(const Model *k, int method)
{
    ControlLayout c;
    c.ddq = id_layout(k, method).size;
    c.acc = c.ddq + k->N;
    c.err = c.acc + 6;
    c.pos = c.err + 6;
    c.rot = c.pos + 3;
    c.vel = c.rot + 9;
    c.cond = c.vel + 6;
    c.size = c.cond + 2;
    return c;
}
