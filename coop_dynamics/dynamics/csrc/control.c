/* id_node's computed-torque control step (control/controller.py control_step): the object's state through
 * arm 1, the pose error with the rotation log, task-space PD, the joint accelerations through the grasp
 * kinematics (eqs. 13-16, minimum norm for redundant arms), the Jacobians' condition numbers by a warm-started
 * one-sided Jacobi SVD, then the distribution. */
#include "kernel.h"

/* the reference sample: position 3, rotation 9 (row-major), twist 6, acceleration 6 (world frame, at C);
 * set: [max condition, kp 6, kd 6, bounded's settings 3, weights N]
 * out: control_layout: [id output (id_layout), ddq N, commanded acceleration 6, pose error 6, object position 3,
 *       object rotation 9, object twist 6, largest condition number, arm of the failing Jacobian] */
int control_step(const Model *k, const double *obj, const double *q, const double *dq, const double *ref_p,
                 const double *ref_R, const double *ref_v, const double *ref_a, const double *set, int method,
                 double *out, double *warm)
{
    const double *kp = set + SET_KP, *kd = set + SET_KD, *bounds = set + SET_BOUNDS, *weights = set + SET_WEIGHTS;
    const int N = k->N, r = k->r, d = k->d;
    const IdLayout l = id_layout(k, method);
    const ControlLayout c = control_layout(k, method);
    double *ddq = out + c.ddq, *acc = out + c.acc, *err = out + c.err, *pos = out + c.pos, *rot = out + c.rot,
           *vel = out + c.vel, *cond = out + c.cond;
    for (int i = 0; i < N; i++)
        if (!(isfinite(q[i]) && isfinite(dq[i]))) return NON_FINITE;
    Chain C;
    chain_compute(k, obj, q, dq, &C, ARM_INVERSE);
    const Arm *A0 = &C.arm[0];
    double t[3], Rt[9];
    for (int x = 0; x < 3; x++) pos[x] = A0->pe[x] + C.s[0][x];
    memcpy(rot, C.Rc, sizeof(double) * 9);
    cross3(C.omega, C.s[0], t);
    for (int x = 0; x < 3; x++) {
        vel[x] = A0->ve[x] + t[x];
        vel[3 + x] = C.omega[x];
        err[x] = ref_p[x] - pos[x];
    }
    for (int i = 0; i < 3; i++)  /* R_ref R^T */
        for (int j = 0; j < 3; j++)
            Rt[3 * i + j] = ref_R[3 * i] * rot[3 * j] + ref_R[3 * i + 1] * rot[3 * j + 1] + ref_R[3 * i + 2] * rot[3 * j + 2];
    rotation_log(Rt, err + 3);
    for (int x = 0; x < 6; x++) acc[x] = ref_a[x] + kd[x] * (ref_v[x] - vel[x]) + kp[x] * err[x];
    /* joint accelerations: J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m (minimum norm for redundant arms) */
    const double max_cond = set[SET_MAX_COND];
    cond[0] = 0.0;
    cond[1] = -1.0;
    for (int a = 0; a < r; a++) {
        const int n = C.arm[a].n;
        const double cn = condition_number_from(d, n, &C.Jr[a][0][0], MAXN, warm ? warm + WARM_SVD * a : NULL);
        if (!(cn < max_cond)) {
            cond[0] = cn;
            cond[1] = a;
            return SINGULAR_JACOBIAN;
        }
        if (cn > cond[0]) cond[0] = cn;
        double rhs[MAXN > 6 ? MAXN : 6];
        for (int x = 0; x < d; x++) {
            double v = -C.beta[a][x] - C.jdq[a][x];
            for (int b = 0; b < d; b++) v += C.W[a][b][x] * acc[k->rows[b]];
            rhs[x] = v;
        }
        if (solve_task_rows(d, n, &C.Jr[a][0][0], MAXN, rhs, ddq + k->off[a])) {
            cond[0] = INFINITY;
            cond[1] = a;
            return SINGULAR_JACOBIAN;
        }
    }
    double tau_arm[MAXJ];
    for (int a = 0; a < r; a++) arm_torques(k->arm[a], &C.arm[a], ddq + k->off[a], tau_arm + k->off[a]);
    double acc_obj[6], y[6];
    object_motion(k, &C, ddq, acc_obj, y);
    double lo[MAXJ], hi[MAXJ];
    if (method == BOUNDED) envelope(k, dq, lo, hi);
    const BoundedArgs ba = {bounds, lo, hi};
    Shared sh;
    sh.have_g = sh.have_h = 0;
    int rc = distribute(k, &C, obj, tau_arm, y, method, weights, &ba, &sh, out);
    if (rc) return rc;
    memcpy(out + l.Y, y, sizeof(double) * d);
    memcpy(out + l.acc, acc_obj, sizeof(double) * d);
    for (Index i = 0; i < c.acc; i++)
        if (!isfinite(out[i])) return NON_FINITE;
    return OK;
}
