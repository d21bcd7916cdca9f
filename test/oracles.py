"""Independent reference models ("oracles") of the arms and the closed chain.

The oracle models use none of coop_dynamics' kinematics or dynamics: they are rebuilt from
the bare model data (:class:`coop_dynamics.model.system.Arm`, :class:`coop_dynamics.model.system.System`) in

* Pinocchio (``pin``): one model per arm (:func:`arm_model`), and a closed-chain model of a
  whole system (:func:`closed_chain_model`) in which the object is a rigid body appended to
  arm 1's last link and every other arm's end effector is welded to it by a 6-D
  ``RigidConstraintModel`` (solved by ``pin.constraintDynamics``, the exact KKT solution);
* MuJoCo: an MJCF model of the same system (:func:`mujoco_xml`) with the object a child of
  arm 1's last link and ``<equality><weld>`` (a stiff *soft* constraint) to the other arms.

Frame conventions of coop_dynamics that the oracles reproduce:

* joint i's frame ``T_i = T_{i-1} * origin_i * Rot(axis_i, q_i)``, ``T_0`` the base;
  the end-effector (EE) frame is the last joint frame times ``tool``;
  the object frame (at its centre C) is the EE frame times ``grasp``, for every arm;
* Jacobians and accelerations in world axes at the EE origin (Pinocchio's
  ``LOCAL_WORLD_ALIGNED`` of the EE frame);
* grasp wrench F_m: wrench of arm m's EE **on the object**, force and moment about the EE
  origin, world axes, ``[f; n]``.

Two helpers do call coop_dynamics, on purpose: :func:`random_spatial_system` places the
grasps with ``arm_frames`` (so the random loop closes in coop_dynamics' own convention, which
the arm tests check against Pinocchio separately), and :func:`coop_paper_run` caches the run
under test so the Pinocchio and MuJoCo files share it within one pytest process.

Units: SI, angles in rad.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from coop_dynamics.model.rotations import matrix_to_quaternion, rpy_to_matrix
from coop_dynamics.model.system import Arm, Link, Motor, System

# --------------------------------------------------------------------------- random arms


def random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A physically valid inertia tensor (about the COM): a random box of ``mass``, randomly turned."""
    a, b, c = rng.uniform(0.03, 0.4, 3)
    principal = mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    rot = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
    return rot @ np.diag(principal) @ rot.T


def random_spatial_arm(rng: np.random.Generator, n: int = 6, name: str = "rand") -> Arm:
    """A spatial arm with random joint origins, origin rotations, axes, masses and inertias.

    Axes are random unit vectors (not aligned with any frame axis), the COMs are off the
    link axes, the base and tool poses are non-trivial: every term of the dynamics is exercised.
    """
    links = []
    for i in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        mass = float(rng.uniform(0.5, 5.0))
        links.append(
            Link(
                joint_name=f"{name}_joint{i + 1}",
                origin_position=rng.uniform(-0.4, 0.4, 3),
                origin_rotation=rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
                axis=axis,
                mass=mass,
                com=rng.uniform(-0.2, 0.2, 3),
                inertia=random_inertia(rng, mass),
            )
        )
    return Arm(
        name=name,
        base_position=rng.uniform(-0.5, 0.5, 3),
        base_rotation=rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
        links=tuple(links),
        tool_position=rng.uniform(-0.2, 0.2, 3),
        tool_rotation=rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
        motors=tuple(Motor(1.0, 1.0) for _ in range(n)),
        grasp_position=rng.uniform(-0.2, 0.2, 3),
        grasp_rotation=rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)),
    )


# --------------------------------------------------------------------------- Pinocchio: arms


def _se3(rotation: np.ndarray, position: np.ndarray) -> pin.SE3:
    return pin.SE3(np.array(rotation, dtype=float), np.array(position, dtype=float))


def _revolute(axis: np.ndarray) -> pin.JointModel:
    """RX/RY/RZ when the axis is a positive frame axis, otherwise RevoluteUnaligned."""
    axis = np.asarray(axis, dtype=float)
    for k, joint in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        e = np.zeros(3)
        e[k] = 1.0
        if np.allclose(axis, e, atol=0.0, rtol=0.0):
            return joint()
    return pin.JointModelRevoluteUnaligned(axis)


def add_arm(model: pin.Model, arm: Arm) -> tuple[list[int], int]:
    """Append ``arm`` to ``model`` as a chain hanging from the universe.

    Returns:
        the joint ids (base to tip) and the id of the EE frame ``<arm.name>_ee``.
    """
    parent = 0
    ids = []
    for i, link in enumerate(arm.links):
        placement = _se3(link.origin_rotation, link.origin_position)
        if i == 0:
            placement = _se3(arm.base_rotation, arm.base_position) * placement
        parent = model.addJoint(parent, _revolute(link.axis), placement, link.joint_name)
        model.appendBodyToJoint(
            parent,
            pin.Inertia(link.mass, np.asarray(link.com, float), np.asarray(link.inertia, float)),
            pin.SE3.Identity(),
        )
        ids.append(parent)
    ee = model.addFrame(
        pin.Frame(f"{arm.name}_ee", parent, _se3(arm.tool_rotation, arm.tool_position), pin.FrameType.OP_FRAME)
    )
    return ids, ee


def arm_model(arm: Arm, gravity: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)) -> tuple[pin.Model, int]:
    """Pinocchio model of one arm (fixed base) and the id of its EE frame."""
    model = pin.Model()
    model.name = arm.name
    _, ee = add_arm(model, arm)
    model.gravity.linear = np.asarray(gravity, dtype=float)
    return model, ee


@dataclass
class ArmOracle:
    """Pinocchio's answers for one arm at one state."""

    inertia: np.ndarray  # crba, symmetrised
    bias: np.ndarray  # rnea(q, dq, 0): Coriolis + centrifugal + gravity
    jacobian: np.ndarray  # EE frame Jacobian, LOCAL_WORLD_ALIGNED
    jdot_qdot: np.ndarray  # EE classical acceleration at ddq = 0, no gravity, LOCAL_WORLD_ALIGNED
    ee_position: np.ndarray
    ee_rotation: np.ndarray


def arm_oracle(model: pin.Model, ee: int, q: np.ndarray, dq: np.ndarray) -> ArmOracle:
    data = model.createData()
    q = np.asarray(q, float)
    dq = np.asarray(dq, float)
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    bias = pin.rnea(model, data, q, dq, np.zeros(model.nv)).copy()
    pin.forwardKinematics(model, data, q, dq, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, q)
    jac = pin.getFrameJacobian(model, data, ee, pin.LOCAL_WORLD_ALIGNED).copy()
    acc = pin.getFrameClassicalAcceleration(model, data, ee, pin.LOCAL_WORLD_ALIGNED).vector.copy()
    pose = data.oMf[ee]
    return ArmOracle(m, bias, jac, acc, pose.translation.copy(), pose.rotation.copy())


# --------------------------------------------------------------------------- Pinocchio: closed chain


@dataclass
class ClosedChainOracle:
    """Pinocchio model of a closed chain: the object welded to arm 1, the other arms welded to the object.

    Attributes:
        system: the coop_dynamics system it mirrors.
        model, data: one Pinocchio model holding every arm (joint order = the stacked q).
        ee_frames: EE frame id of each arm.
        object_frame: frame id of the object's frame (on arm 1's last joint).
        constraints, constraint_datas: one 6-D LOCAL constraint per arm 2..r; ``joint1`` is
            arm m's last joint at the object frame as seen from arm m, ``joint2`` arm 1's last
            joint at the object frame. ``lambda`` (6 per constraint, c1 = object frame through
            arm m) is the wrench applied **on arm m** at C, object axes.
        settings: proximal settings (the planar 6-D constraint has three identically zero rows).
    """

    system: System
    model: pin.Model
    data: pin.Data
    ee_frames: list[int]
    object_frame: int
    constraints: pin.StdVec_RigidConstraintModel
    constraint_datas: pin.StdVec_RigidConstraintData
    settings: pin.ProximalSettings
    last_joints: list[int] = field(default_factory=list)


def closed_chain_model(
    system: System, baumgarte: tuple[float, float] = (0.0, 0.0), mu: float = 1e-10, max_iter: int = 50
) -> ClosedChainOracle:
    """Build the Pinocchio closed-chain oracle of ``system``.

    Args:
        baumgarte: (Kp, Kd) of the constraint stabilisation, 1/s^2 and 1/s (0 for an exact
            instantaneous answer).
        mu, max_iter: proximal regularisation of ``constraintDynamics``: the result is the
            exact constrained acceleration once the iterations converge (to 1e-14 here).
    """
    model = pin.Model()
    model.name = system.name
    ee_frames, last = [], []
    for arm in system.arms:
        ids, ee = add_arm(model, arm)
        ee_frames.append(ee)
        last.append(ids[-1])
    arm1 = system.arms[0]
    grasp1 = _se3(arm1.tool_rotation, arm1.tool_position) * _se3(arm1.grasp_rotation, arm1.grasp_position)
    model.appendBodyToJoint(
        last[0], pin.Inertia(system.obj.mass, np.zeros(3), np.asarray(system.obj.inertia, float)), grasp1
    )
    obj_frame = model.addFrame(pin.Frame("object", last[0], grasp1, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.asarray(system.gravity, dtype=float)
    constraints = pin.StdVec_RigidConstraintModel()
    for k in range(1, len(system.arms)):
        arm = system.arms[k]
        grasp = _se3(arm.tool_rotation, arm.tool_position) * _se3(arm.grasp_rotation, arm.grasp_position)
        cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, last[k], grasp, last[0], grasp1, pin.LOCAL)
        cm.name = f"weld_{arm.name}"
        cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(float(baumgarte[0]), float(baumgarte[1])))
        constraints.append(cm)
    datas = pin.StdVec_RigidConstraintData()
    for cm in constraints:
        datas.append(cm.createData())
    data = model.createData()
    pin.initConstraintDynamics(model, data, constraints, datas)
    settings = pin.ProximalSettings(1e-14, mu, max_iter)
    return ClosedChainOracle(system, model, data, ee_frames, obj_frame, constraints, datas, settings, last)


@dataclass
class ClosedChainAnswer:
    """Pinocchio's closed-chain forward dynamics at one state.

    Attributes:
        ddq: joint accelerations (N,).
        grasp_wrenches: (r, 6) wrench of each arm's EE on the object at the EE origin, world axes.
        object_acceleration: (6,) classical [a_C; alpha] of the object, world axes.
    """

    ddq: np.ndarray
    grasp_wrenches: np.ndarray
    object_acceleration: np.ndarray


def _transport_to_ee(wrench_c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Wrench [f; n_C] about C -> the same wrench about the EE origin, ``s`` = C - EE origin (W_m^-1)."""
    f, n = wrench_c[:3], wrench_c[3:]
    return np.concatenate([f, n + np.cross(s, f)])


def closed_chain_dynamics(
    oracle: ClosedChainOracle, q: np.ndarray, dq: np.ndarray, tau: np.ndarray
) -> ClosedChainAnswer:
    """ddq and the grasp wrenches by ``pin.constraintDynamics`` (exact KKT solution).

    The wrench of arm m >= 2 on the object is minus the constraint force on arm m; the wrench
    of arm 1 follows from the object's Newton-Euler equations
    ``sum_m W_m F_m = [m_c (a_C - g); K alpha + w x K w]`` (eq. 11).
    """
    model, data, system = oracle.model, oracle.data, oracle.system
    q = np.asarray(q, float)
    dq = np.asarray(dq, float)
    tau = np.asarray(tau, float)
    ddq = pin.constraintDynamics(
        model, data, q, dq, tau, oracle.constraints, oracle.constraint_datas, oracle.settings
    ).copy()
    pin.forwardKinematics(model, data, q, dq, ddq)
    pin.updateFramePlacements(model, data)
    obj_pose = data.oMf[oracle.object_frame]
    r_obj, p_c = obj_pose.rotation, obj_pose.translation
    acc = pin.getFrameClassicalAcceleration(model, data, oracle.object_frame, pin.LOCAL_WORLD_ALIGNED).vector.copy()
    omega = pin.getFrameVelocity(model, data, oracle.object_frame, pin.LOCAL_WORLD_ALIGNED).angular
    k_world = r_obj @ system.obj.inertia @ r_obj.T
    y = np.concatenate(
        [system.obj.mass * (acc[:3] - system.gravity), k_world @ acc[3:] + np.cross(omega, k_world @ omega)]
    )
    r = len(system.arms)
    wrenches = np.zeros((r, 6))
    total_c = np.zeros(6)
    for k in range(1, r):
        lam = oracle.constraint_datas[k - 1].contact_force.vector  # on arm k, at C, object axes (c1 frame)
        c1 = oracle.constraint_datas[k - 1].oMc1
        on_object_c = -np.concatenate([c1.rotation @ lam[:3], c1.rotation @ lam[3:]])
        total_c += on_object_c
        s = p_c - data.oMf[oracle.ee_frames[k]].translation
        wrenches[k] = _transport_to_ee(on_object_c, s)
    s1 = p_c - data.oMf[oracle.ee_frames[0]].translation
    wrenches[0] = _transport_to_ee(y - total_c, s1)
    return ClosedChainAnswer(ddq, wrenches, acc)


def constraint_residual(oracle: ClosedChainOracle, q: np.ndarray) -> np.ndarray:
    """(r-1, 6) pose error [dp; dtheta] of the object frame through arm m vs through arm 1 (world)."""
    model, data = oracle.model, oracle.data
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    out = []
    m1 = data.oMf[oracle.object_frame]
    for k, last in enumerate(oracle.last_joints[1:]):
        mk = data.oMi[last] * oracle.constraints[k].joint1_placement
        out.append(np.concatenate([mk.translation - m1.translation, pin.log3(mk.rotation @ m1.rotation.T)]))
    return np.array(out)


def kinetic_energy(oracle: ClosedChainOracle, q: np.ndarray, dq: np.ndarray) -> float:
    """Kinetic energy of the whole chain (arms + object), J."""
    return float(pin.computeKineticEnergy(oracle.model, oracle.data, np.asarray(q, float), np.asarray(dq, float)))


def potential_energy(oracle: ClosedChainOracle, q: np.ndarray) -> float:
    """Gravity potential energy of the whole chain, J."""
    return float(pin.computePotentialEnergy(oracle.model, oracle.data, np.asarray(q, float)))


def simulate_rk4(
    oracle: ClosedChainOracle, q0: np.ndarray, dq0: np.ndarray, tau_fn, duration: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classical RK4 of ``pin.constraintDynamics`` (Baumgarte as set in the oracle's constraints).

    Args:
        tau_fn: ``tau_fn(t, q, dq) -> tau``.

    Returns:
        t (K+1,), q (K+1, N), dq (K+1, N).
    """
    steps = int(round(duration / dt))
    n = len(q0)
    ts = np.arange(steps + 1) * dt
    qs = np.empty((steps + 1, n))
    dqs = np.empty((steps + 1, n))
    q = np.array(q0, float)
    v = np.array(dq0, float)
    qs[0], dqs[0] = q, v
    model, data = oracle.model, oracle.data

    def f(t, q, v):
        return pin.constraintDynamics(
            model, data, q, v, tau_fn(t, q, v), oracle.constraints, oracle.constraint_datas, oracle.settings
        ).copy()

    for k in range(steps):
        t = ts[k]
        a1 = f(t, q, v)
        q2, v2 = q + 0.5 * dt * v, v + 0.5 * dt * a1
        a2 = f(t + 0.5 * dt, q2, v2)
        q3, v3 = q + 0.5 * dt * v2, v + 0.5 * dt * a2
        a3 = f(t + 0.5 * dt, q3, v3)
        q4, v4 = q + dt * v3, v + dt * a3
        a4 = f(t + dt, q4, v4)
        q = q + dt / 6.0 * (v + 2 * v2 + 2 * v3 + v4)
        v = v + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        qs[k + 1], dqs[k + 1] = q, v
    return ts, qs, dqs


def loop_consistent_velocity(
    oracle: ClosedChainOracle, q: np.ndarray, rng: np.random.Generator, scale: float = 1.0
) -> np.ndarray:
    """A random joint velocity in the null space of the constraint Jacobian at ``q`` (rad/s)."""
    model, data = oracle.model, oracle.data
    q = np.asarray(q, float)
    pin.computeJointJacobians(model, data, q)
    jc = pin.getConstraintsJacobian(model, data, oracle.constraints, oracle.constraint_datas)
    _, sv, vt = np.linalg.svd(jc)
    rank = int(np.sum(sv > 1e-10 * max(1.0, sv[0])))
    null = vt[rank:].T
    return scale * null @ rng.normal(size=null.shape[1])


def project_to_loop(oracle: ClosedChainOracle, q: np.ndarray, iters: int = 20) -> np.ndarray:
    """Gauss-Newton projection of ``q`` onto the loop-closure manifold (min-norm steps)."""
    model, data = oracle.model, oracle.data
    q = np.array(q, float)
    for _ in range(iters):
        res = constraint_residual(oracle, q).reshape(-1)
        if np.max(np.abs(res)) < 1e-14:
            break
        pin.computeJointJacobians(model, data, q)
        pin.framesForwardKinematics(model, data, q)
        rows = []
        for k, last in enumerate(oracle.last_joints[1:]):
            jk = pin.getFrameJacobian(
                model, data, last, oracle.constraints[k].joint1_placement, pin.LOCAL_WORLD_ALIGNED
            )
            j1 = pin.getFrameJacobian(model, data, oracle.object_frame, pin.LOCAL_WORLD_ALIGNED)
            rows.append(jk - j1)
        jac = np.vstack(rows)
        q = q - np.linalg.lstsq(jac, res, rcond=1e-10)[0]
    return q


# --------------------------------------------------------------------------- MuJoCo


def _quat_wxyz(rot: np.ndarray) -> str:
    x, y, z, w = matrix_to_quaternion(np.asarray(rot, float))
    return f"{w:.17g} {x:.17g} {y:.17g} {z:.17g}"


def _vec(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _inertial(link_mass: float, com: np.ndarray, inertia: np.ndarray) -> str:
    i = np.asarray(inertia, float)
    full = [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
    return f'<inertial pos="{_vec(com)}" mass="{link_mass:.17g}" fullinertia="{_vec(full)}"/>'


def mujoco_xml(
    system: System,
    timestep: float = 5e-4,
    solref: tuple[float, float] = (0.002, 1.0),
    solimp: tuple[float, ...] = (0.9999, 0.9999, 0.001, 0.5, 2.0),
    integrator: str = "RK4",
) -> str:
    """MJCF of ``system``: the arms as hinge chains, the object a child of arm 1's last link,
    welded to a ``<arm>_grasp`` body on every other arm's last link.

    Bodies carry the exact link inertias (``<inertial fullinertia>``); there are no geoms, so
    there is no contact; joints have no damping, armature or friction. The weld is MuJoCo's
    soft constraint, made stiff by ``solref`` (time constant, damping ratio) and ``solimp``.
    """
    lines = [
        f'<mujoco model="{system.name}">',
        '  <compiler angle="radian" autolimits="true" boundmass="0" boundinertia="0"/>',
        f'  <option timestep="{timestep:.17g}" gravity="{_vec(system.gravity)}" integrator="{integrator}">',
        '    <flag contact="disable" energy="enable"/>',
        "  </option>",
        "  <worldbody>",
    ]
    for k, arm in enumerate(system.arms):
        indent = "    "
        closes = []
        for i, link in enumerate(arm.links):
            pos, rot = np.asarray(link.origin_position, float), np.asarray(link.origin_rotation, float)
            if i == 0:
                pos = arm.base_position + arm.base_rotation @ pos
                rot = arm.base_rotation @ rot
            lines.append(f'{indent}<body name="{link.joint_name}_body" pos="{_vec(pos)}" quat="{_quat_wxyz(rot)}">')
            lines.append(f"{indent}  {_inertial(link.mass, link.com, link.inertia)}")
            lines.append(
                f'{indent}  <joint name="{link.joint_name}" type="hinge" pos="0 0 0" axis="{_vec(link.axis)}"/>'
            )
            closes.append(f"{indent}</body>")
            indent += "  "
        grasp_p = arm.tool_position + arm.tool_rotation @ arm.grasp_position
        grasp_r = arm.tool_rotation @ arm.grasp_rotation
        lines.append(
            f'{indent}<site name="{arm.name}_ee" pos="{_vec(arm.tool_position)}" quat="{_quat_wxyz(arm.tool_rotation)}"/>'
        )
        if k == 0:
            lines.append(f'{indent}<body name="object" pos="{_vec(grasp_p)}" quat="{_quat_wxyz(grasp_r)}">')
            lines.append(f"{indent}  {_inertial(system.obj.mass, np.zeros(3), system.obj.inertia)}")
            lines.append(f"{indent}</body>")
        else:
            # a massless marker body at the object frame as arm k sees it
            lines.append(f'{indent}<body name="{arm.name}_grasp" pos="{_vec(grasp_p)}" quat="{_quat_wxyz(grasp_r)}"/>')
        lines.extend(reversed(closes))
    lines.append("  </worldbody>")
    lines.append("  <equality>")
    for arm in system.arms[1:]:
        lines.append(
            f'    <weld name="weld_{arm.name}" body1="object" body2="{arm.name}_grasp" relpose="0 0 0 1 0 0 0" '
            f'solref="{_vec(solref)}" solimp="{_vec(solimp)}"/>'
        )
    lines.append("  </equality>")
    lines.append("  <actuator>")
    for name in system.joint_names:
        lines.append(f'    <motor name="{name}_motor" joint="{name}" gear="1"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines)


def random_spatial_system(
    rng: np.random.Generator,
    r: int = 2,
    n: int = 6,
    gravity: tuple[float, float, float] | np.ndarray = (0.0, 0.0, -9.81),
) -> System:
    """r random spatial arms holding a random object, the loop closed at random joint angles.

    Arm 1's grasp is random; every other arm's grasp is derived so that, at the returned
    ``initial_positions``, its end effector holds the object exactly where arm 1 holds it.
    """
    from dataclasses import replace

    from coop_dynamics.model.kinematics import arm_frames
    from coop_dynamics.model.system import RigidObject

    arms = [random_spatial_arm(rng, n, name=f"arm{k + 1}") for k in range(r)]
    q0 = rng.uniform(-np.pi, np.pi, (r, n))
    f1 = arm_frames(arms[0], q0[0])
    rot_c = f1.ee_rotation @ arms[0].grasp_rotation
    p_c = f1.ee_position + f1.ee_rotation @ arms[0].grasp_position
    for k in range(1, r):
        fk = arm_frames(arms[k], q0[k])
        arms[k] = replace(
            arms[k], grasp_position=fk.ee_rotation.T @ (p_c - fk.ee_position), grasp_rotation=fk.ee_rotation.T @ rot_c
        )
    mass = float(rng.uniform(1.0, 5.0))
    obj = RigidObject(mass, random_inertia(rng, mass))
    nt = r * n
    return System(
        f"random_{r}x{n}",
        tuple(arms),
        obj,
        np.asarray(gravity, float),
        "spatial",
        q0.reshape(-1),
        np.zeros(nt),
        np.zeros(nt),
    )


# --------------------------------------------------------------------------- shared coop_dynamics runs


@functools.lru_cache(maxsize=None)
def coop_paper_run(duration: float = 2.0, dt: float = 1e-3):
    """coop_dynamics' own simulation of the paper's system under its constant torques.

    Cached: the Pinocchio and MuJoCo test files compare against the same run, and one run of
    the pure-Python integrator costs ~20 s (2000 RK4 steps with projection).
    """
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.model.config import default_config_path, load_system

    return simulate(load_system(default_config_path()), None, duration, dt)


def closed_states(
    system,
    oracle: ClosedChainOracle,
    count: int,
    seed: int,
    spread: float = 0.3,
    velocity_scale: float = 1.0,
    tau_offset=0.0,
    tau_scale: float = 1.0,
) -> list:
    """Random loop-closing ``(q, dq, tau)``: q0 perturbed by ``spread`` and projected by Pinocchio,
    dq in the constraint null space, ``tau = tau_offset + N(0, tau_scale)``."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        q = project_to_loop(oracle, system.initial_positions + rng.normal(0.0, spread, system.dof))
        if np.max(np.abs(constraint_residual(oracle, q))) > 1e-12:
            continue
        dq = loop_consistent_velocity(oracle, q, rng, scale=velocity_scale)
        tau = tau_offset + rng.normal(0.0, tau_scale, system.dof)
        out.append((q, dq, tau))
    return out
