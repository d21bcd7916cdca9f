"""The leanest closed-chain step we could write with Pinocchio from Python: the anchor of bench_core's ratios.

:class:`LeanPinocchio` computes what ``coop_dynamics`` computes per sample - the ``zero_internal``
and ``optimal`` (equal weights) inverse dynamics, id_node's computed-torque control step, and
the two payload terms of the exact DLCC - with one Pinocchio model holding every arm and as few
Python-level calls as we found. It is built independently of coop_dynamics' kinematics and
dynamics: URDF arms by ``pin.buildModelFromUrdf`` of the config's file (non-arm joints such as
the Panda's fingers locked at 0 by ``pin.buildReducedModel``, the root placed so the config's
base link sits at its base pose, as ``test/test_real_arms.py`` does); arms given by link data
(config/paper.yaml) joint by joint from our dataclasses, as ``test/oracles.py`` does. Only the
path of the URDF (``coop_dynamics.model.urdf.resolve_package_uri``) and the grasps come from
coop_dynamics.

The formulation (all vectors world axes, twists ``[v; w]``, wrenches ``[f; n]``):

* Object frames: each arm's last joint carries a frame at the object's centre C, ``tool * grasp``;
  its LOCAL_WORLD_ALIGNED Jacobian is ``J_C,m = W_m^-T J_m`` and its classical acceleration at
  ``ddq = 0`` is ``W_m^-T (Jdot_m dq_m) + beta_m`` - the grasp algebra of eqs. 13-16 done by Pinocchio.
* ``zero_internal``: ``tau = I ddq - Re + J^T W^+ Y`` with ``W^+ = (1/r)[W_m^-1]`` means every arm
  applies ``Y / r`` at C, i.e. each arm carries a body of 1/r of the object's mass and inertia
  welded at C (Y is linear in the inertia). So the model has that share appended to every arm's
  last joint (``appendBodyToJoint``) and the whole zero-internal inverse dynamics is ONE
  ``pin.rnea`` - exact whenever the motion keeps the loop closed (what inverse dynamics
  requires anyway: then the object's motion through every arm is the same). For a planar
  system (every joint axis along world z, which the config loader enforces) the rows that
  coop_dynamics drops (f_z, n_x, n_y) meet zero Jacobian rows, so the 6-D rnea is the reduced model.
* ``optimal`` (Q = I): ``tau = tau_0 + G z`` with ``z = -(G^T G)^-1 G^T tau_0`` is the projection
  of ``tau_0`` off ``range(G)``, ``G = J^T V``; column block k of G is ``(J_C,k - J_C,1)^T``, and its
  range is the same in any frame, so ``G^T`` is the world-frame ``data.J`` (task rows) with the
  columns of arm 1 negated (arm k's kept). For two arms the signs fold out:
  ``G^T G = J J^T``, ``G^T tau = J (s * tau)``, ``G z = s * (J^T z)``. So: the share rnea, one
  ``computeJointJacobians(q)``, three small products and one LAPACK ``dposv`` (d x d).
* control step (``coop_dynamics.control.controller.control_step``): ``forwardKinematics(q, dq, 0)`` and
  ``computeJointJacobians``; per arm the object frame's Jacobian and classical acceleration
  (``getFrameJacobian``, ``getFrameClassicalAcceleration``, LWA); the object's pose from arm 1's
  object frame (``updateFramePlacement``), its twist ``J_C,1 dq``; ``e = [p_ref - p; log3(R_ref R^T)]``,
  ``a = a_ref + kd (v_ref - v) + kp e``; per arm ``J_C,m ddq_m = a - abias_m`` (task rows: the
  same constraint as coop_dynamics' ``J_m ddq_m = W_m^T a - beta_m - Jdot_m dq_m``, hence the
  same minimum-norm solution), stacked block-diagonally over the arms and solved in one LAPACK
  call (``dgesv`` when every arm is square, else ``J^T (J J^T)^-1 b`` by ``dposv``); then the
  share rnea (and the projection for ``optimal``, from the ``data.J`` already computed). Unlike
  coop_dynamics it computes no Jacobian condition numbers (the refusal of singular states).
* payload terms (``coop_dynamics.load.capacity.payload_torque_terms``): the torques are affine in the
  payload m, so ``tau(0)`` = the share rnea of a model carrying the payload at 0 kg (payload
  "object": no object at all; "point": the bare object) and ``dtau/dm`` = the share rnea at
  1 kg more minus it (both projected for ``optimal``, one dposv with two right-hand sides);
  :meth:`LeanPinocchio.capacity` loops over the samples and applies eq. 36's closed form in numpy.

What we measured (``python benchmarks/lean_pinocchio.py --rounds 100`` re-measures it; µs per
call, best of 100 rounds of 200 calls, the variants' rounds interleaved; pinocchio 4.1.0,
numpy 2.4.6, this shared 2-core VM at load average ~1.2 - expect +-20 % between runs; every
variant gives the kept one's torques to 1e-9, checked by the script and by
test/test_bench_anchor.py):

=====================================================================  =======  ==========  =======
variant                                                                 paper    two Pandas  two UR5
=====================================================================  =======  ==========  =======
zero_internal: ONE rnea, the object shared among the arms (kept)        3.0      5.0         4.6
zero_internal: rnea of the bare arms + FK(q, dq, ddq) +                 38       42          42
  computeJointJacobians + the object frames' classical acceleration,
  velocity, placement, getFrameJacobian x r; Y and J^T W^+ Y in numpy
  (the textbook route; ``np.cross`` avoided: ~40 µs a call here)
zero_internal: FK + Y in numpy, then rnea of the bare arms with         53       58          61
  ``fext`` (-Y/r at each object frame, in its joint's frame)
optimal: share rnea + data.J, signs folded, dposv (kept)                17       20          19
optimal: G^T from computeFrameJacobian x r (LWA at C)                   23       26          25
optimal: np.linalg.solve instead of LAPACK dposv                        32       36          37
control step, zero_internal (kept)                                      44       55          53
control step, optimal (kept)                                            56       66          67
control step, J_C of every arm from data.J by one twist transform       45       59-63       59
control step, np.linalg.solve (square) / np.linalg.pinv (Panda)         63       190-210     77
payload terms, zero_internal (two share rneas)                          6.2      10          9.4
payload terms, optimal                                                  35       41          41
=====================================================================  =======  ==========  =======

On 3- to 14-element arrays a numpy call costs ~0.5-2 µs and a Pinocchio call ~0.4-1.5 µs, so the
anchor's time is its number of Python-level calls: ~1 for zero_internal, ~12 for optimal, ~30
for the control step. ``np.linalg`` costs ~10-20 µs a call here (pinv ~80 µs), hence LAPACK
through ``scipy.linalg.lapack``; ``np.tile`` ~6 µs and 2-D fancy indexing ~4 µs (``take``: ~1.4).
The previous anchor (bench_core's ``PinocchioID``: one model per arm, crba, per-arm rnea, FK and
Jacobians, the grasp matrices built per call) took ~400 µs per sample.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from scipy.linalg.lapack import dgesv, dposv

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _se3(rotation, position) -> pin.SE3:
    return pin.SE3(np.array(rotation, dtype=float), np.array(position, dtype=float))


def _revolute(axis) -> pin.JointModel:
    """RX/RY/RZ for a positive frame axis, else RevoluteUnaligned (as test/oracles.py)."""
    axis = np.asarray(axis, dtype=float)
    for k, joint in enumerate((pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)):
        if np.array_equal(axis, np.eye(3)[k]):
            return joint()
    return pin.JointModelRevoluteUnaligned(axis)


def _append_dataclass_arm(model: pin.Model, arm) -> tuple[int, pin.SE3]:
    """Append an arm given by link data; returns its last joint and the EE frame in that joint."""
    parent = 0
    for i, link in enumerate(arm.links):
        placement = _se3(link.origin_rotation, link.origin_position)
        if i == 0:
            placement = _se3(arm.base_rotation, arm.base_position) * placement
        parent = model.addJoint(parent, _revolute(link.axis), placement, link.joint_name)
        model.appendBodyToJoint(
            parent,
            pin.Inertia(float(link.mass), np.asarray(link.com, float), np.asarray(link.inertia, float)),
            pin.SE3.Identity(),
        )
    return parent, _se3(arm.tool_rotation, arm.tool_position)


def _append_urdf_arm(model: pin.Model, arm, entry: dict, config: Path) -> tuple[pin.Model, int, pin.SE3]:
    """Append an arm read by ``pin.buildModelFromUrdf`` (other joints locked at 0), its base link at the base pose."""
    from coop_dynamics.model.urdf import resolve_package_uri  # the package:// path only

    file = entry["file"]
    path = resolve_package_uri(file) if file.startswith("package://") else (config.resolve().parent / file)
    full = pin.buildModelFromUrdf(str(path))
    prefix = entry.get("joint_prefix", "")
    wanted = [name[len(prefix) :] for name in arm.joint_names]
    lock = [full.getJointId(n) for n in full.names[1:] if n not in wanted]
    sub = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if list(sub.names[1:]) != wanted:
        raise ValueError(f"{path}: joints {list(sub.names[1:])} are not the arm's {wanted}")
    for i in range(1, sub.njoints):
        sub.names[i] = prefix + sub.names[i]
    for i in range(1, sub.nframes):  # unique frame names for several arms from one file
        frame = sub.frames[i]
        frame.name = prefix + frame.name
        sub.frames[i] = frame
    data = sub.createData()
    pin.framesForwardKinematics(sub, data, pin.neutral(sub))
    root_in_base = data.oMf[sub.getFrameId(prefix + entry["base_link"])].inverse()
    model = pin.appendModel(model, sub, 0, _se3(arm.base_rotation, arm.base_position) * root_in_base)
    tip = model.frames[model.getFrameId(prefix + entry["tip_link"])]
    return model, tip.parentJoint, tip.placement


class LeanPinocchio:
    """Closed-chain inverse dynamics, control step and payload terms with Pinocchio (see the module docstring).

    Args:
        system: the coop_dynamics system (arms, grasps, object, gravity, workspace).
        config: its YAML (default ``system.source``): arms with a ``urdf:`` entry are read from
            that URDF by Pinocchio; the others are built from the system's link data.

    Methods take one sample (``(N,)`` float arrays). ``method`` is ``"zero_internal"`` or ``"optimal"``.
    """

    def __init__(self, system, config: str | Path | None = None) -> None:
        self.system = system
        r, d, n = len(system.arms), system.task_dim, system.dof
        self.r, self.d, self.n = r, d, n
        config = config if config is not None else system.source
        entries = [None] * r
        if config is not None:
            arms_cfg = yaml.safe_load(Path(config).read_text())["arms"]
            entries = [a.get("urdf") if isinstance(a, dict) else None for a in arms_cfg]
        model = pin.Model()
        model.name = system.name
        ends = []
        for arm, entry in zip(system.arms, entries):
            if entry is None:
                joint, ee = _append_dataclass_arm(model, arm)
            else:
                model, joint, ee = _append_urdf_arm(model, arm, entry, Path(config))
            ends.append((joint, ee * _se3(arm.grasp_rotation, arm.grasp_position)))  # object frame in the last joint
        if tuple(model.names[1:]) != tuple(system.joint_names):
            raise ValueError(f"joint order {tuple(model.names[1:])} != the system's {system.joint_names}")
        model.gravity.linear = np.asarray(system.gravity, dtype=float)
        self.object_frames = [
            model.addFrame(pin.Frame(f"object_via_{arm.name}", j, placement, pin.FrameType.OP_FRAME))
            for arm, (j, placement) in zip(system.arms, ends)
        ]
        self.obj1 = self.object_frames[0]
        self._ends = ends
        self.arms_model = model
        self.arms_data = model.createData()
        # the model the inverse dynamics and the control step run on: 1/r of the object on each arm
        self.model = self.with_object(system.obj)
        self.data = self.model.createData()
        # payload terms: the same model at 0 kg and at 1 kg of payload (as system.obj.with_mass counts it)
        payload = system.payload
        base = system.obj.with_mass(0.0, payload)
        self.payload_models = [self.with_object(base), self.with_object(system.obj.with_mass(1.0, payload))]
        self.payload_datas = [m.createData() for m in self.payload_models]
        self.rows = np.array(system.task_rows)
        self.spatial = d == 6
        self.stack_rows = (np.arange(r)[:, None] * 6 + self.rows[None, :]).reshape(-1)  # (6r) -> (r d)
        self.tile_rows = np.tile(self.rows, r)  # acc (6) -> (r d)
        self.first_rows = np.tile(np.arange(d), r - 1)
        self.square = all(a.dof == d for a in system.arms)
        masks = np.zeros((r, n))
        for k, sl in enumerate(system.arm_slices):
            masks[k, sl] = 1.0
        self.signs = masks[1:] - masks[0]  # G^T's column signs: arm k's joints +1, arm 1's -1
        self.sign = self.signs[0]
        self.zero = np.zeros(n)
        self.stall = np.asarray(system.stall_torques, dtype=float)
        self.slope = self.stall / np.asarray(system.no_load_speeds, dtype=float)
        if not self.spatial:
            self._check_planar()

    def with_object(self, obj) -> pin.Model:
        """The arms with 1/r of ``obj`` (mass, inertia about C) welded at each arm's object frame."""
        model = pin.Model(self.arms_model)
        share = pin.Inertia(float(obj.mass) / self.r, np.zeros(3), np.asarray(obj.inertia, float) / self.r)
        for joint, placement in self._ends:
            model.appendBodyToJoint(joint, share, placement)
        return model

    def _check_planar(self) -> None:
        """A planar system must move in the plane: world Jacobian rows z, wx, wy zero everywhere."""
        rng = np.random.default_rng(0)
        for q in (self.system.initial_positions, rng.uniform(-np.pi, np.pi, self.n)):
            jac = pin.computeJointJacobians(self.arms_model, self.arms_data, q)
            if np.max(np.abs(jac[[2, 3, 4]])) > 1e-12:
                raise ValueError(f"{self.system.name}: planar workspace but a joint axis is not along world z")

    # ------------------------------------------------------------------ inverse dynamics

    def inverse_dynamics(self, q, dq, ddq, method: str = "zero_internal") -> np.ndarray:
        """Joint torques ``(N,)`` for a loop-closing motion (coop_dynamics.load.inverse.inverse_dynamics)."""
        tau = pin.rnea(self.model, self.data, q, dq, ddq)
        if method == "zero_internal":
            return tau
        jac = pin.computeJointJacobians(self.model, self.data, q)
        if self.r == 2:  # G^T = J_r diag(sign): G^T G = J_r J_r^T, G^T tau = J_r (sign tau), G z = sign (J_r^T z)
            jr, sign = (jac if self.spatial else jac.take(self.rows, 0)), self.sign
            return tau - sign * dposv(jr.dot(jr.T), jr.dot(sign * tau))[1].dot(jr)
        gt = self._gt(jac)
        return tau - dposv(gt.dot(gt.T), gt.dot(tau))[1].dot(gt)

    def _gt(self, jac) -> np.ndarray:
        """G^T ((r-1) d, N) from the world-frame joint Jacobian ``data.J`` (same range as J^T V)."""
        if not self.spatial:
            jac = jac.take(self.rows, 0)
        if self.r == 2:
            return jac * self.sign
        return (jac[None] * self.signs[:, None, :]).reshape(-1, self.n)

    def trajectory_inverse_dynamics(self, q, dq, ddq, method: str = "zero_internal") -> np.ndarray:
        """The per-sample loop over a trajectory ``(T, N)``: ``(T, N)`` torques."""
        if method == "zero_internal":
            rnea, model, data = pin.rnea, self.model, self.data
            return np.array([rnea(model, data, a, b, c) for a, b, c in zip(q, dq, ddq)])
        step = self.inverse_dynamics
        return np.array([step(a, b, c, method) for a, b, c in zip(q, dq, ddq)])

    # ------------------------------------------------------------------ control

    def control_step(
        self, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, kp, kd, method: str = "zero_internal"
    ) -> np.ndarray:
        """Torques of one computed-torque step (coop_dynamics.control.controller.control_step; gains per axis, (6,))."""
        model, data, frames = self.model, self.data, self.object_frames
        pin.forwardKinematics(model, data, q, dq, self.zero)
        jac = pin.computeJointJacobians(model, data)
        if self.r == 2:
            f1, f2 = frames
            jc = np.concatenate(
                (pin.getFrameJacobian(model, data, f1, LWA), pin.getFrameJacobian(model, data, f2, LWA))
            )
            bias = np.concatenate(
                (
                    pin.getFrameClassicalAcceleration(model, data, f1, LWA).vector,
                    pin.getFrameClassicalAcceleration(model, data, f2, LWA).vector,
                )
            )
        else:
            jc = np.concatenate([pin.getFrameJacobian(model, data, f, LWA) for f in frames])
            bias = np.concatenate([pin.getFrameClassicalAcceleration(model, data, f, LWA).vector for f in frames])
        pose = pin.updateFramePlacement(model, data, self.obj1)
        err = np.concatenate((ref_position - pose.translation, pin.log3(ref_rotation.dot(pose.rotation.T))))
        # the object's twist v_C = J_C,1 dq (eq. 13): rows 0-5 of the stack are arm 1's frame Jacobian
        acc = ref_acceleration + kd * (ref_twist - jc[:6].dot(dq)) + kp * err
        if self.spatial:
            rhs = acc[self.tile_rows] - bias
        else:
            jc, rhs = jc.take(self.stack_rows, 0), acc[self.tile_rows] - bias[self.stack_rows]
        if self.square:
            ddq = dgesv(jc, rhs)[2]
        else:  # minimum norm: J^T (J J^T)^-1 b, block-diagonal over the arms
            ddq = dposv(jc.dot(jc.T), rhs)[1].dot(jc)
        tau = pin.rnea(model, data, q, dq, ddq)
        if method == "zero_internal":
            return tau
        if self.r == 2:  # as in inverse_dynamics, from the world-frame data.J
            jr, sign = (jac if self.spatial else jac.take(self.rows, 0)), self.sign
            return tau - sign * dposv(jr.dot(jr.T), jr.dot(sign * tau))[1].dot(jr)
        gt = self._gt(jac)
        return tau - dposv(gt.dot(gt.T), gt.dot(tau))[1].dot(gt)

    # ------------------------------------------------------------------ capacity

    def payload_terms(self, q, dq, ddq, method: str = "zero_internal") -> tuple[np.ndarray, np.ndarray]:
        """``(tau(0), dtau/dm)`` of one sample (coop_dynamics.load.capacity.payload_torque_terms)."""
        (m0, m1), (d0, d1) = self.payload_models, self.payload_datas
        t0 = pin.rnea(m0, d0, q, dq, ddq)
        t1 = pin.rnea(m1, d1, q, dq, ddq)
        if method == "optimal":
            gt = self._gt(pin.computeJointJacobians(m0, d0, q))
            both = np.stack((t0, t1), 1)
            both = both - gt.T.dot(dposv(gt.dot(gt.T), gt.dot(both))[1])
            t0, t1 = both[:, 0], both[:, 1]
        return t0, t1 - t0

    def capacity(self, q, dq, ddq, method: str = "zero_internal") -> float:
        """Exact DLCC (kg) along a trajectory ``(T, N)``: the per-sample payload terms, then eq. 36's bound in numpy.

        Every sample and joint bounds the payload m by ``lo <= tau(0) + m dtau/dm <= hi``; the
        capacity is the smallest upper bound (nan when no m >= 0 fits, inf when nothing binds).
        """
        terms = [self.payload_terms(a, b, c, method) for a, b, c in zip(q, dq, ddq)]
        a = np.array([t[0] for t in terms])
        b = np.array([t[1] for t in terms])
        hi = self.stall - self.slope * dq
        lo = -self.stall - self.slope * dq
        eps = 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            upper = np.minimum(np.where(b > eps, (hi - a) / b, np.inf), np.where(b < -eps, (lo - a) / b, np.inf))
            lower = np.maximum(np.where(b < -eps, (hi - a) / b, -np.inf), np.where(b > eps, (lo - a) / b, -np.inf))
        cap, least = float(np.min(upper)), max(float(np.max(lower)), 0.0)
        flat_outside = (np.abs(b) <= eps) & ((a > hi) | (a < lo))
        return float("nan") if np.any(flat_outside) or cap < least or cap < 0 else cap


# ---------------------------------------------------------------------- alternatives (re-measure the docstring)


class _Alternatives(LeanPinocchio):
    """The variants we measured and did not keep (same torques; used by :func:`main` only)."""

    def __init__(self, system, config=None) -> None:
        super().__init__(system, config)
        self.mass = float(system.obj.mass)
        self.k_body = np.asarray(system.obj.inertia, dtype=float)
        self.g = np.asarray(system.gravity, dtype=float)
        self.fext = pin.StdVec_Force()
        for _ in range(self.arms_model.njoints):
            self.fext.append(pin.Force.Zero())
        self.twist_transform = np.eye(6)
        self.tile6 = np.tile(np.arange(6), self.r)
        block = np.zeros((6 * self.r, self.n))
        for k, sl in enumerate(system.arm_slices):
            block[6 * k : 6 * (k + 1), sl] = 1.0
        self.block = block if self.spatial else block[self.stack_rows]

    def _object_wrench(self, model, data):
        """Y at C (world axes) through arm 1, after forwardKinematics(q, dq, ddq)."""
        f1 = self.obj1
        acc = pin.getFrameClassicalAcceleration(model, data, f1, LWA).vector
        w = pin.getFrameVelocity(model, data, f1, LWA).angular
        rot = pin.updateFramePlacement(model, data, f1).rotation
        k = rot.dot(self.k_body).dot(rot.T)
        return np.concatenate((self.mass * (acc[:3] - self.g), k.dot(acc[3:]) + pin.skew(w).dot(k.dot(w))))

    def zero_internal_textbook(self, q, dq, ddq):
        """rnea of the bare arms + FK + the object frames' terms + Y and J^T W^+ Y in numpy."""
        model, data = self.arms_model, self.arms_data
        tau = pin.rnea(model, data, q, dq, ddq)
        pin.forwardKinematics(model, data, q, dq, ddq)
        pin.computeJointJacobians(model, data)
        y = self._object_wrench(model, data)
        jsum = pin.getFrameJacobian(model, data, self.object_frames[0], LWA)
        for f in self.object_frames[1:]:
            jsum = jsum + pin.getFrameJacobian(model, data, f, LWA)  # disjoint columns
        if not self.spatial:
            jsum, y = jsum.take(self.rows, 0), y[self.rows]
        return tau + y.dot(jsum) / self.r

    def zero_internal_fext(self, q, dq, ddq):
        """FK + Y in numpy, then one rnea of the bare arms with -Y/r at every object frame (StdVec_Force)."""
        model, data, fext = self.arms_model, self.arms_data, self.fext
        pin.forwardKinematics(model, data, q, dq, ddq)
        y = self._object_wrench(model, data) / -self.r
        for (joint, placement), f in zip(self._ends, self.object_frames):
            rot = pin.updateFramePlacement(model, data, f).rotation
            fext[joint] = placement.act(pin.Force(rot.T.dot(y[:3]), rot.T.dot(y[3:])))
        return pin.rnea(model, data, q, dq, ddq, fext)

    def optimal_frame_jacobians(self, q, dq, ddq):
        """G^T from computeFrameJacobian (LWA at C) of every arm instead of data.J."""
        model, data = self.model, self.data
        tau = pin.rnea(model, data, q, dq, ddq)
        jc = [pin.computeFrameJacobian(model, data, q, f, LWA) for f in self.object_frames]
        gt = np.concatenate([j - jc[0] for j in jc[1:]])
        if not self.spatial:
            gt = gt.take(self.stack_rows[: len(gt) // 6 * self.d], 0)
        return tau - dposv(gt.dot(gt.T), gt.dot(tau))[1].dot(gt)

    def optimal_numpy_solve(self, q, dq, ddq):
        """The kept optimal path with np.linalg.solve for the d x d normal equations."""
        tau = pin.rnea(self.model, self.data, q, dq, ddq)
        jac = pin.computeJointJacobians(self.model, self.data, q)
        if self.r == 2:
            jr, sign = (jac if self.spatial else jac.take(self.rows, 0)), self.sign
            return tau - sign * np.linalg.solve(jr.dot(jr.T), jr.dot(sign * tau)).dot(jr)
        gt = self._gt(jac)
        return tau - np.linalg.solve(gt.dot(gt.T), gt.dot(tau)).dot(gt)

    def control_twist_transform(
        self, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, kp, kd, method="zero_internal"
    ):
        """The kept control step with every J_C from data.J by one 6x6 twist transform to C (arm 1's)."""
        model, data, frames = self.model, self.data, self.object_frames
        pin.forwardKinematics(model, data, q, dq, self.zero)
        jw = pin.computeJointJacobians(model, data)
        pose = pin.updateFramePlacement(model, data, self.obj1)
        p = pose.translation
        err = np.concatenate((ref_position - p, pin.log3(ref_rotation.dot(pose.rotation.T))))
        acc = ref_acceleration + kd * (ref_twist - pin.getFrameVelocity(model, data, self.obj1, LWA).vector) + kp * err
        x = self.twist_transform
        x[:3, 3:] = pin.skew(p).T  # v_C = v_O - p x w
        bias = np.concatenate([pin.getFrameClassicalAcceleration(model, data, f, LWA).vector for f in frames])
        if self.spatial:
            jc, rhs = x.dot(jw).take(self.tile6, 0) * self.block, acc[self.tile_rows] - bias
        else:
            jc = x.dot(jw).take(self.tile_rows, 0) * self.block
            rhs = acc[self.tile_rows] - bias[self.stack_rows]
        ddq = dgesv(jc, rhs)[2] if self.square else dposv(jc.dot(jc.T), rhs)[1].dot(jc)
        tau = pin.rnea(model, data, q, dq, ddq)
        if method == "zero_internal":
            return tau
        d = self.d
        gt = jc[d:] - jc[:d] if self.r == 2 else jc[d:] - jc[self.first_rows]
        return tau - dposv(gt.dot(gt.T), gt.dot(tau))[1].dot(gt)

    def control_numpy_linalg(
        self, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, kp, kd, method="zero_internal"
    ):
        """The kept control step with np.linalg.solve (square arms) / np.linalg.pinv (redundant) as coop's reference."""
        model, data, frames = self.model, self.data, self.object_frames
        pin.forwardKinematics(model, data, q, dq, self.zero)
        pin.computeJointJacobians(model, data)
        pose = pin.updateFramePlacement(model, data, self.obj1)
        err = np.concatenate((ref_position - pose.translation, pin.log3(ref_rotation.dot(pose.rotation.T))))
        acc = ref_acceleration + kd * (ref_twist - pin.getFrameVelocity(model, data, self.obj1, LWA).vector) + kp * err
        jc = np.concatenate([pin.getFrameJacobian(model, data, f, LWA) for f in frames])
        bias = np.concatenate([pin.getFrameClassicalAcceleration(model, data, f, LWA).vector for f in frames])
        rhs = acc[self.tile_rows] - (bias if self.spatial else bias[self.stack_rows])
        if not self.spatial:
            jc = jc.take(self.stack_rows, 0)
        ddq = np.linalg.solve(jc, rhs) if self.square else np.linalg.pinv(jc).dot(rhs)
        tau = pin.rnea(model, data, q, dq, ddq)
        if method == "zero_internal":
            return tau
        d = self.d
        gt = jc[d:] - jc[:d] if self.r == 2 else jc[d:] - jc[self.first_rows]
        return tau - np.linalg.solve(gt.dot(gt.T), gt.dot(tau)).dot(gt)


def best_of(fns, rounds: int, number: int = 1) -> list[float]:
    """Smallest mean time per call (s) of each function, their rounds interleaved (so all see the same load)."""
    import time

    best = [np.inf] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[i] = min(best[i], (time.perf_counter() - t0) / number)
    return best


def _interleaved_best_us(fns, rounds: int = 60, number: int = 200) -> list[float]:
    """:func:`best_of` in µs."""
    return [b * 1e6 for b in best_of(fns, rounds, number)]


def main(argv=None) -> int:  # pragma: no cover - a measurement, run by hand
    """Measure the kept path and the alternatives on config/paper.yaml and config/two_pandas.yaml."""
    import argparse

    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root))
    from coop_dynamics.dynamics.simulation import simulate
    from coop_dynamics.model.config import load_system
    from coop_dynamics.model.kinematics import object_pose
    from coop_dynamics.model.rotations import rotation_exp

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--configs", default="paper,two_pandas")
    ap.add_argument("--rounds", type=int, default=60)
    args = ap.parse_args(argv)
    cols, table = [], {}
    for name in args.configs.split(","):
        system = load_system(root / "config" / f"{name}.yaml")
        alt = _Alternatives(system)
        run = simulate(system, None, 0.05, 1e-3)
        q, dq, ddq = run.q[25], run.dq[25], run.ddq[25]
        p, rot = object_pose(system, q)
        planar = system.task_dim == 3
        ref = (
            p + 0.01 * np.array([1.0, -1.0, 0.0 if planar else 0.5]),
            rotation_exp(np.array([0.0, 0.0, 0.02]) if planar else np.array([0.01, -0.02, 0.03])) @ rot,
            np.array([0.1, 0.05, 0, 0, 0, 0.1]),
            np.array([0.2, 0.1, 0, 0, 0, 0.2]),
        )
        kp, kd = np.full(6, 100.0), np.full(6, 20.0)
        rows = [
            ("zero_internal: one rnea with the object shares (kept)", lambda: alt.inverse_dynamics(q, dq, ddq), None),
            (
                "zero_internal: textbook (rnea + FK + frames + numpy Y, J^T W^+ Y)",
                lambda: alt.zero_internal_textbook(q, dq, ddq),
                "zi",
            ),
            ("zero_internal: FK + numpy Y + rnea with fext", lambda: alt.zero_internal_fext(q, dq, ddq), "zi"),
            (
                "optimal: share rnea + data.J, signs folded, dposv (kept)",
                lambda: alt.inverse_dynamics(q, dq, ddq, "optimal"),
                None,
            ),
            ("optimal: computeFrameJacobian x r", lambda: alt.optimal_frame_jacobians(q, dq, ddq), "opt"),
            ("optimal: np.linalg.solve", lambda: alt.optimal_numpy_solve(q, dq, ddq), "opt"),
            (
                "control zero_internal: getFrameJacobian x r, LAPACK (kept)",
                lambda: alt.control_step(q, dq, *ref, kp, kd),
                None,
            ),
            ("control optimal (kept)", lambda: alt.control_step(q, dq, *ref, kp, kd, "optimal"), None),
            ("control zero_internal: J_C = X(p) data.J", lambda: alt.control_twist_transform(q, dq, *ref, kp, kd), "c"),
            (
                "control zero_internal: np.linalg.solve / pinv",
                lambda: alt.control_numpy_linalg(q, dq, *ref, kp, kd),
                "c",
            ),
            ("payload terms zero_internal (2 rnea)", lambda: alt.payload_terms(q, dq, ddq), None),
            ("payload terms optimal", lambda: alt.payload_terms(q, dq, ddq, "optimal"), None),
        ]
        kept = {
            "zi": alt.inverse_dynamics(q, dq, ddq),
            "opt": alt.inverse_dynamics(q, dq, ddq, "optimal"),
            "c": alt.control_step(q, dq, *ref, kp, kd),
        }
        for what, fn, same in rows:
            if same is not None:
                err = float(np.max(np.abs(fn() - kept[same])))
                assert err < 1e-9, (what, err)
        for (what, _, _), t in zip(rows, _interleaved_best_us([fn for _, fn, _ in rows], args.rounds)):
            table.setdefault(what, []).append(t)
        cols.append(name)
    print(f"{'variant':70s} " + " ".join(f"{c:>11s}" for c in cols) + "   (us per call)")
    for what, ts in table.items():
        print(f"{what:70s} " + " ".join(f"{t:11.1f}" for t in ts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
