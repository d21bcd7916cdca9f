/*
 * The compiled closed-chain kernel: the per-sample work of every system the config language
 * describes (r >= 2 arms of any number of revolute joints, planar or spatial, YAML or URDF).
 *
 * The same equations as the numpy reference (coop_dynamics/dynamics/gibbs_appell.py,
 * model/kinematics.py, dynamics/object_dynamics.py, dynamics/closed_chain.py, load/distribution.py,
 * load/bounded.py, load/capacity.py, control/controller.py, dynamics/trajectory.py, load/reachability.py),
 * written out over C arrays for one sample at a time; the batch entry points loop over samples here, not in
 * Python.
 * One family per file (this header is what they share):
 *
 *   linalg.c        small dense algebra: Cholesky, LU, the one-sided Jacobi SVD's condition number,
 *                   the rotation log, minimum-norm solves of the task rows
 *   model.c         the packed constants (unpack), the motors' envelope, the output layouts
 *   arm.c           one arm by the recursive Gibbs-Appell formulation (eqs. 9-10), in named passes:
 *                   kinematics, the bias recursion base to tip (ddq = 0), the gradient of the Gibbs
 *                   function tip to base (-Re_m, O(n)), its Hessian I_m by composite bodies (O(n^2));
 *                   the inverse dynamics' gradient at the actual ddq (arm_torques, O(n))
 *   chain.c         the grasp matrices W_m, W_m^-1 (eqs. 1-8), the object's Newton-Euler terms
 *                   (eqs. 11-13), every 6-D quantity reduced to the task rows (planar: x, y, theta_z =
 *                   rows 0, 1, 5: how a planar system is the special case); loop closure
 *   forward.c       the closed-chain forward dynamics (eqs. 20-27: the object merged into arm 1, the
 *                   grasp constraints Lambda ddq = gamma by the Schur complement)
 *   integration.c   projection onto the constraint manifold, the RK4 step, the plant's step
 *   distribution.c  the inverse dynamics of every distribution (eqs. 28-35), one function per method
 *   qp.c            bounded's least-distance QP (Lawson-Hanson NNLS)
 *   capacity.c      the closed-form DLCC (eq. 36)
 *   control.c       id_node's computed-torque control step
 *   ik.c            the closed-chain inverse kinematics of an object path (eqs. 13-16)
 *   reachability.c  one linearisation pass of the time-optimal timing of a path (TOPP-RA, Pham & Pham 2018):
 *                   the envelope's linear rows, the intervals' lines, the backward pass of controllable sets
 *                   and the greedy forward pass on an active set of lines (no Model: plain arrays)
 *   ../_chain_kernel.c  the Python glue (argument checks once at the entry, then the calls above)
 *
 * Model/data split (as Pinocchio's): the constants of a system are one read-only flat buffer
 * (packed by coop_dynamics/dynamics/kernel.py with the offsets named below, which it reads from
 * the kernel); the payload (object mass and inertia) is a separate small buffer owned by the
 * caller's workspace. No global state, so calls from several threads never interfere; batch calls
 * release the GIL. Scratch lives on the C stack of the call, except bounded's constraint matrices
 * (malloc'd: up to MAXQ x (MAXC + 1) values; a failed allocation is NO_MEMORY, a MemoryError in Python).
 * Stack use with MAXN 16 and MAXR 8 (sizeof on x86-64; frames from gcc -fstack-usage at -O3): an Arm is
 * 7.6 KB, a Chain 73 KB, Shared 56 KB; the largest frames are control_step and inverse_dynamics
 * (133 KB each), project_position (100 KB) and rk4_step (84 KB); with distribute and the QP below them
 * the deepest call stays under 250 KB, well inside a thread's default 8 MB stack; reach_pass (no Model) takes
 * up to REACH_STACK_BYTES (256 KB) for its tables, more from malloc. These grow with
 * MAXN^2 MAXR^2 (Shared's G and H): raise the limits with that in mind.
 * Matrices are row-major. No numpy headers: every array is a C-contiguous float64 buffer.
 * test/test_kernel.py holds every output equal to the numpy reference (1e-12); test/test_reachability_kernel.py
 * reachability.c's.
 */
#ifndef COOP_KERNEL_H
#define COOP_KERNEL_H

#include <math.h>
#include <stddef.h>
#include <string.h>

/* ------------------------------------------------------------------ limits */
#define MAXN 16               /* joints per arm */
#define MAXR 8                /* arms */
#define MAXJ (MAXN * MAXR)    /* joints in all */
#define MAXC (6 * (MAXR - 1)) /* internal-wrench coordinates */
#define MAXQ (2 * MAXJ + 2 * MAXC)  /* bounded's constraints: both envelope sides of every joint, the box */
#define RELEASE_GIL_FROM 16   /* samples x payloads of a call from which it lets the GIL go */

typedef ptrdiff_t Index;      /* sample counts and buffer offsets (Py_ssize_t in the glue) */

/* ------------------------------------------------------------------ the packed constants
 * [HEAD_* (HEADER values), then per arm: ARM_* (ARM_HEAD values), then per link LINK_* (LINK values)] */
enum {
    HEAD_ARMS = 0, HEAD_TASK_DIM = 1, HEAD_ROWS = 2 /* 6 */, HEAD_GRAVITY = 8 /* 3 */, HEADER = 11
};
enum {
    ARM_DOF = 0, ARM_BASE_P = 1, ARM_BASE_R = 4, ARM_TOOL_P = 13, ARM_TOOL_R = 16, ARM_GRASP_P = 25,
    ARM_GRASP_R = 28, ARM_HEAD = 37
};
enum {
    LINK_ORIGIN_P = 0, LINK_ORIGIN_R = 3, LINK_AXIS = 12, LINK_MASS = 15, LINK_COM = 16, LINK_INERTIA = 19,
    LINK_STALL = 28, LINK_NO_LOAD = 29, LINK = 30
};
/* a payload: [mass, inertia about C in the object frame (9)] */
enum { PAYLOAD_MASS = 0, PAYLOAD_INERTIA = 1, PAYLOAD = 10 };
/* control_step's settings: [max condition, kp 6, kd 6, bounded's 3, weights N] */
enum { SET_MAX_COND = 0, SET_KP = 1, SET_KD = 7, SET_BOUNDS = 13, SET_WEIGHTS = 16 };
/* control_step's warm state, per arm: [k, V (k x k, k <= 6)] */
enum { WARM_SVD = 37 };
/* plant_step's info: [violation, projected (1 / 0 / -1), largest |dq|, object state (OBJECT_STATE)] */
enum { OBJECT_STATE = 18, PLANT_INFO = 3 + OBJECT_STATE };
/* capacity's out: [capacity, its sample, joint, max side, minimum, flat sample, flat joint, bad sample] */
enum { CAPACITY_OUT = 8 };
/* ik's settings and info */
enum { IK_TOLERANCE = 0, IK_MAX_ITERATIONS = 1, IK_DAMPING = 2, IK_MAX_COND = 3, IK_SETTINGS = 4 };
enum { IK_STATUS = 0, IK_SAMPLE = 1, IK_ARM = 2, IK_VALUE = 3, IK_ITERATIONS = 4, IK_INFO = 5 };
/* reach_pass's settings: [K_S (lo, hi), the x_0 allowed (lo, hi), then load/reachability.py's constants: CHORD_RATIO,
 * FLAT, X_CAP, TANGENT_FLOOR, EMPTY_TOLERANCE, FORWARD_TOLERANCE, ROW_TOLERANCE, ACTIVE_ROUNDS]; its info:
 * [interval of an empty controllable set (-1: none), rounds of the active set, 1 when the profile met every line];
 * its envelope: REACH_BLOCKS blocks of P x n (a, b, c, limit, kappa) */
enum {
    REACH_END = 0, REACH_START = 2, REACH_CHORD_RATIO = 4, REACH_FLAT = 5, REACH_X_CAP = 6, REACH_TANGENT_FLOOR = 7,
    REACH_EMPTY_TOLERANCE = 8, REACH_FORWARD_TOLERANCE = 9, REACH_ROW_TOLERANCE = 10, REACH_MAX_ROUNDS = 11,
    REACH_SETTINGS = 12
};
enum { REACH_FAILED = 0, REACH_ROUNDS = 1, REACH_MET = 2, REACH_INFO = 3 };
enum { REACH_BLOCKS = 5 };
#define REACH_STACK_BYTES (256 * 1024)  /* reach_pass's scratch on the stack up to this, malloc'd above */

/* ------------------------------------------------------------------ codes */
enum Status {
    OK = 0, SINGULAR_BLOCK = 1, SINGULAR_SCHUR = 2, BAD_SIZES = 3, NON_FINITE = 4, SINGULAR_JACOBIAN = 5,
    SINGULAR_GQG = 6, SINGULAR_INERTIAL = 7, NO_MEMORY = 8, IK_NO_CONVERGENCE = 9, IK_UNREACHABLE = 10
};
enum Method { ZERO_INTERNAL = 0, OPTIMAL = 1, ZERO_INTERNAL_INERTIAL = 2, PARTS = 3, BOUNDED = 4, METHODS = 5 };
/* what arm_compute / chain_compute compute besides the kinematics (FK, J, J-dot q-dot, the ddq = 0 recursion) */
enum ArmTerms { ARM_KINEMATICS = 0, ARM_FORWARD = 1, ARM_INVERSE = 2 };

/* ------------------------------------------------------------------ data */
typedef struct {
    int r, d, N;
    int rows[6];
    double g[3];
    int n[MAXR], off[MAXR];   /* joints, first joint's index */
    const double *arm[MAXR];  /* each arm's ARM_* block, followed by its links' LINK_* blocks */
} Model;

typedef struct {
    int n;
    double R[MAXN][9], p[MAXN][3], z[MAXN][3], c[MAXN][3], Iw[MAXN][9];
    double pe[3], Re[9];
    double J[6][MAXN];        /* end-effector Jacobian, 6-D */
    double M[MAXN][MAXN];     /* I_m */
    double re[MAXN];          /* Re_m */
    double jdq[6], ve[6];     /* J-dot q-dot, end-effector twist */
    double w[MAXN][3], al[MAXN][3], ac[MAXN][3];  /* link angular velocity, and at ddq = 0 angular and COM acceleration */
} Arm;

typedef struct {
    Arm arm[MAXR];
    double s[MAXR][3];
    double W[MAXR][6][6], Wi[MAXR][6][6];  /* reduced W_m, W_m^-1 (d x d) */
    double Jr[MAXR][6][MAXN];              /* reduced J_m */
    double jdq[MAXR][6], beta[MAXR][6];    /* reduced J-dot q-dot, lever term */
    double Rc[9], omega[3], Kw[9];         /* object rotation, angular velocity, world inertia */
    double Mc[6][6], hc[6];                /* reduced diag(m I, K_c), [-m g; w x K w] */
    double Jc[6][MAXN], c1[6];             /* J_c = W_1^-T J_1, c_1 */
} Chain;

/* the merged model's inertia I~, factored block by block (forward.c) */
typedef struct {
    double L[MAXR][MAXN][MAXN], inv[MAXR][MAXN];
} MergedInertia;

/* bounded's settings: [internal force bound, internal moment bound (inf: none), keep the envelope (0/1)] and
 * the envelope at the sample's rates */
typedef struct {
    const double *bounds, *lo, *hi;
} BoundedArgs;

/* what distribute computes once per sample and every payload of the sample shares: the internal-wrench map
 * G and, for optimal, the Cholesky factor of G^T Q G (neither depends on the payload) */
typedef struct {
    int have_g, have_h;
    double G[MAXJ * MAXC];
    double H[MAXC][MAXC];
} Shared;

/* the output layout of one sample and payload of inverse_dynamics (model.c: id_layout) */
typedef struct {
    Index tau, wrenches, internal, tau0, f0, G, V, Y, acc, feasible, size;  /* -1: not in this method's output */
} IdLayout;

/* the output layout of control_step: the inverse dynamics' values, then these */
typedef struct {
    Index ddq, acc, err, pos, rot, vel, cond, size;
} ControlLayout;

/* ------------------------------------------------------------------ small helpers (inline: every file's inner loops) */
static inline void cross3(const double *a, const double *b, double *o)
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    o[0] = x; o[1] = y; o[2] = z;
}

static inline double dot3(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline void mv3(const double *m, const double *v, double *o)
{
    double x = m[0] * v[0] + m[1] * v[1] + m[2] * v[2];
    double y = m[3] * v[0] + m[4] * v[1] + m[5] * v[2];
    double z = m[6] * v[0] + m[7] * v[1] + m[8] * v[2];
    o[0] = x; o[1] = y; o[2] = z;
}

static inline void mm3(const double *a, const double *b, double *o)
{
    double t[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) t[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(o, t, sizeof t);
}

/* o = a b^T (3 x 3) */
static inline void mmt3(const double *a, const double *b, double *o)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) o[3 * i + j] = a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2];
}

#include "linalg.h"

/* ------------------------------------------------------------------ the families' entry points */
/* linalg.c */
double condition_number_from(int rows, int cols, const double *a, int lda, double *warm);
double condition_number(int rows, int cols, const double *a, int lda);
void rotation_log(const double *R, double *out);
int solve_task_rows(int d, int n, const double *J, int ldj, double *rhs, double *x);

/* model.c */
int unpack(const double *c, Index len, Model *k);
void envelope(const Model *k, const double *dq, double *lo, double *hi);
IdLayout id_layout(const Model *k, int method);
ControlLayout control_layout(const Model *k, int method);

/* arm.c */
void arm_kinematics(const double *ac, const double *q, Arm *A);
void arm_twist(Arm *A, const double *dq);
void arm_bias(const double *ac, const double *dq, const double *g, Arm *A);
void arm_world_inertias(const double *ac, Arm *A);
void arm_gibbs_gradient(const double *ac, Arm *A);
void arm_gibbs_hessian(const double *ac, Arm *A);
void arm_compute(const double *ac, const double *q, const double *dq, const double *g, Arm *A, int terms);
void arm_torques(const double *ac, const Arm *A, const double *ddq, double *tau);

/* chain.c */
void chain_compute(const Model *k, const double *obj, const double *q, const double *dq, Chain *C, int terms);
void object_terms(const Model *k, const double *obj, Chain *C);
void object_motion(const Model *k, const Chain *C, const double *ddq0, double *acc, double *y);
double violation(const Model *k, const Chain *C, const double *dq);
void loop_residual(const Model *k, const Chain *C, double *res);
double loop_error(const Model *k, const double *q);
void object_state(const Model *k, const double *q, const double *dq, double *o);

/* forward.c */
int merged_inertia(const Model *k, const Chain *C, MergedInertia *I);
int constrained(const Model *k, const Chain *C, const MergedInertia *I, const double *x, const double *gam,
                double *out, double *f);
int forward_dynamics(const Model *k, const Chain *C, const double *tau, double *ddq, double *wrench);

/* integration.c */
int project_position(const Model *k, const double *obj, double *q, double tol, int max_iterations);
int project_velocity(const Model *k, const double *obj, const double *q, double *dq);
int rk4_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
             double *q_out, double *dq_out, double *viol);
int plant_step(const Model *k, const double *obj, const double *q, const double *dq, const double *tau, double h,
               double trigger, double tol, double *q_out, double *dq_out, double *info);

/* qp.c */
int bounded_z(int N, int nz, const double *G, const double *tau0, const double *w, const double *lo,
              const double *hi, const double *zb, int use_envelope, double *z, int *feasible);

/* distribution.c */
void internal_wrench_map(const Model *k, const Chain *C, double *G);
int distribute(const Model *k, const Chain *C, const double *obj, const double *tau_arm, const double *y,
               int method, const double *weights, const BoundedArgs *ba, Shared *sh, double *out);
int inverse_dynamics(const Model *k, const double *objs, int P, const double *q, const double *dq,
                     const double *ddq, int method, const double *weights, const double *bounds, double *out);

/* capacity.c */
void capacity_scan(const Model *k, Index T, const double *taus, Index L, const double *dq, double m_a, double m_b,
                   double eps, double *out);
int capacity(const Model *k, const double *objs, Index T, const double *q, const double *dq, const double *ddq,
             int method, const double *weights, const double *bounds, double m_a, double m_b, double eps,
             double *out);

/* control.c */
int control_step(const Model *k, const double *obj, const double *q, const double *dq, const double *ref_p,
                 const double *ref_R, const double *ref_v, const double *ref_a, const double *set, int method,
                 double *out, double *warm);

/* ik.c */
int closed_chain_ik(const Model *k, Index T, const double *t, const double *pos, const double *rot,
                    const double *vel, const double *acc, const double *q_start, const double *settings,
                    double *q, double *dq, double *ddq, double *info);

/* reachability.c */
int reach_pass(Index P, int n, const double *env, const double *x_max, const double *x_bar, const double *fixed,
               const double *delta, const double *hint, const double *settings, double *active, double *x,
               double *sets, double *info);

#endif
