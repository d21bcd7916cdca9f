"""What marker_node draws (issue 24 item 7): the object, the grasps and the internal wrench, as plain shapes.

ROS-free geometry: from the object's pose (centre C, rotation R_C in the world) and the system, the
box at C, each arm's grasp (end-effector) frame, the lever arm from C to it, and arrows of the
internal wrench at C. :func:`msg_adapters.markers.marker_array` turns the shapes into a
``visualization_msgs/MarkerArray``.

Grasp k (``Arm.grasp_position`` g_k: C in the end-effector frame, ``grasp_rotation`` R_gk: the object
frame in the end-effector frame): the end effector's rotation is R_C R_gk^T and its origin
p_C - R_C R_gk^T g_k (the closed chain's own relation, ``model.kinematics.object_poses_from_arms``).

Box: the config's ``object.box`` (m), else the box of the same mass with the same principal moments
(a_x^2 = 6 (I_y + I_z - I_x) / m, and cyclically; the object frame's axes taken as principal axes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coop_dynamics.model.kinematics import arm_frames
from coop_dynamics.model.ranges import Range
from coop_dynamics.model.rotations import matrix_to_quaternion
from coop_dynamics.model.system import System

#: colours (r, g, b, a)
OBJECT_COLOR = (0.2, 0.45, 0.85, 0.6)
GRASP_COLOR = (0.95, 0.6, 0.1, 1.0)
LEVER_COLOR = (0.6, 0.6, 0.6, 1.0)
FORCE_COLOR = (0.85, 0.15, 0.15, 1.0)
TORQUE_COLOR = (0.15, 0.7, 0.25, 1.0)
#: m: grasp sphere diameter, lever line width, arrow shaft diameter
GRASP_SIZE = 0.03
LINE_WIDTH = 0.005
ARROW_WIDTH = 0.01
#: m: the smallest box side drawn (a degenerate inertia gives a flat box, not a negative one)
MIN_SIDE = 1e-3


@dataclass(frozen=True)
class MarkerParameter:
    """One marker_node parameter (all read-only: the node reads them at start)."""

    default: object
    description: str
    range: Range | None = None


#: marker_node's parameters (its descriptors come from here; ``config``: '' = the installed paper.yaml)
MARKER_PARAMETERS: dict[str, MarkerParameter] = {
    "config": MarkerParameter("", "system YAML file (arms, grasps, object box); read at start only"),
    "rate": MarkerParameter(
        10.0,
        "Hz: markers (and /tf) published at most this often, on the steady clock, from the newest object state",
        Range(0.1, 100.0),
    ),
    "source": MarkerParameter(
        "object_state",
        "where the object's pose comes from: object_state (state_topic, the "
        "plant's) | joint_states (arm 1's joint state and forward kinematics: a real robot)",
    ),
    "state_topic": MarkerParameter(
        "object/state",
        "the object pose (nav_msgs/Odometry, the plant's): taken at the "
        "marker rate, newest only (best effort, depth 1)",
    ),
    "joint_states_topic": MarkerParameter(
        "",
        "source joint_states: '' = <arm 1>/joint_states; else one topic with "
        "every arm's joints (joint_state_broadcaster's joint_states)",
    ),
    "world_frame": MarkerParameter("world", "source joint_states: the frame of the markers (the arms' bases' frame)"),
    "wrench_topic": MarkerParameter(
        "object/internal_wrench",
        "id_node's internal wrench (geometry_msgs/WrenchStamped, world axes at C); '' = no wrench arrows",
    ),
    "markers_topic": MarkerParameter("object/markers", "visualization_msgs/MarkerArray out"),
    "force_scale": MarkerParameter(0.01, "m/N: length of the internal force arrow per newton", Range(0.0, 1e3)),
    "torque_scale": MarkerParameter(
        0.05, "m/(N m): length of the internal torque arrow per newton metre", Range(0.0, 1e3)
    ),
    "publish_tf": MarkerParameter(
        True, "the object's frame on /tf (where tf2_msgs is installed; one log line where not)"
    ),
}


@dataclass(frozen=True)
class Shape:
    """One marker: ``kind`` ``cube`` | ``sphere`` | ``arrow`` | ``line_list``, in the world frame.

    cube, sphere: ``position`` (centre), ``quaternion`` (x, y, z, w), ``scale`` (its sides / diameters);
    arrow: ``points`` (tail, head), ``scale`` (shaft diameter, head diameter, head length);
    line_list: ``points`` (pairs), ``scale[0]`` the line width.
    """

    ns: str
    id: int
    kind: str
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    points: tuple[np.ndarray, ...] = ()


def box_size(system: System) -> np.ndarray:
    """The object's box sides (m): the config's, else the inertia-equivalent box (module docstring)."""
    if system.obj.box is not None:
        return np.array(system.obj.box, dtype=float)
    inertia, m = np.asarray(system.obj.inertia, dtype=float), float(system.obj.mass)
    ix, iy, iz = np.diag(inertia)
    sq = 6.0 / max(m, 1e-12) * np.array([iy + iz - ix, iz + ix - iy, ix + iy - iz])
    return np.sqrt(np.maximum(sq, MIN_SIDE**2))


def grasp_frames(system: System, position: np.ndarray, rotation: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each arm's end-effector frame (origin (3,), rotation (3, 3)) in the world, for the object at
    (``position``, ``rotation``) (module docstring)."""
    p_c, r_c = np.asarray(position, dtype=float), np.asarray(rotation, dtype=float)
    out = []
    for arm in system.arms:
        r_e = r_c @ np.asarray(arm.grasp_rotation, dtype=float).T
        out.append((p_c - r_e @ np.asarray(arm.grasp_position, dtype=float), r_e))
    return out


def pose_from_first_arm(system: System, q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The object's pose (C, R_C) through arm 1's joint angles ``q1`` (its grasp; the paper's reference arm)."""
    arm = system.arms[0]
    f = arm_frames(arm, np.asarray(q1, dtype=float))
    return f.ee_position + f.ee_rotation @ arm.grasp_position, f.ee_rotation @ arm.grasp_rotation


def arrow(ns: str, k: int, tail: np.ndarray, vector: np.ndarray, color: tuple[float, float, float, float]) -> Shape:
    """An arrow from ``tail`` along ``vector`` (m); head 2x the shaft, at most a third of its length."""
    length = float(np.linalg.norm(vector))
    head = min(3 * ARROW_WIDTH, length / 3.0) if length > 0 else 0.0
    return Shape(
        ns,
        k,
        "arrow",
        scale=np.array([ARROW_WIDTH, 2 * ARROW_WIDTH, head]),
        color=color,
        points=(np.array(tail, dtype=float), np.array(tail, dtype=float) + vector),
    )


def scene(
    system: System,
    position: np.ndarray,
    rotation: np.ndarray,
    wrench: np.ndarray | None = None,
    force_scale: float = 0.01,
    torque_scale: float = 0.05,
) -> list[Shape]:
    """The shapes of one frame: ``object`` (the box at C), ``grasps`` (a sphere at each end effector, id k, and the
    lever arms C -> grasp, id r), ``internal_wrench`` (force arrow id 0, ``force_scale`` m/N, and torque arrow id 1,
    ``torque_scale`` m/(N m), both from C, world axes) when ``wrench`` (force, torque (6,)) is given and finite."""
    p_c, r_c = np.asarray(position, dtype=float), np.asarray(rotation, dtype=float)
    shapes = [Shape("object", 0, "cube", p_c, matrix_to_quaternion(r_c), box_size(system), OBJECT_COLOR)]
    frames = grasp_frames(system, p_c, r_c)
    for k, (p_e, r_e) in enumerate(frames):
        shapes.append(Shape("grasps", k, "sphere", p_e, matrix_to_quaternion(r_e), np.full(3, GRASP_SIZE), GRASP_COLOR))
    levers = tuple(x for p_e, _ in frames for x in (p_c, p_e))
    shapes.append(
        Shape(
            "grasps", len(frames), "line_list", scale=np.array([LINE_WIDTH, 0.0, 0.0]), color=LEVER_COLOR, points=levers
        )
    )
    if wrench is not None:
        w = np.asarray(wrench, dtype=float)
        if w.shape == (6,) and np.all(np.isfinite(w)):
            shapes.append(arrow("internal_wrench", 0, p_c, force_scale * w[:3], FORCE_COLOR))
            shapes.append(arrow("internal_wrench", 1, p_c, torque_scale * w[3:], TORQUE_COLOR))
    return shapes
