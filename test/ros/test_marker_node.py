"""marker_node over ROS (issue 24 item 7): the installed executable beside a closed loop (reference, id_node,
lockstep plant) publishes MarkerArrays at no more than its rate, the box at an object state the plant published
(same stamp, same pose), the grasps where the core's closed form puts them for that pose, the internal wrench's
arrows from C; without tf2_msgs one line says /tf is skipped. Its CPU use over the run is printed (and bounded)."""

from __future__ import annotations

import os
import time

import launch_utils
import numpy as np
import pytest
from nav_msgs.msg import Odometry  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from coop_dynamics.control.markers import grasp_frames  # noqa: E402
from coop_dynamics.model.config import load_system  # noqa: E402
from coop_dynamics.model.rotations import quaternion_to_matrix  # noqa: E402
from coop_dynamics.nodes.rclpy_compat import take_queued  # noqa: E402

pytestmark = pytest.mark.ros
TIMEOUT = 60.0
RATE = 10.0


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _stamp(s) -> int:
    return s.sec * 1_000_000_000 + s.nanosec


@pytest.mark.timeout(240)
def test_markers_follow_the_object_at_their_rate(start_node, ros_node):
    paper = str(launch_utils.share_path("config", "paper.yaml"))
    system = load_system(paper)
    states: dict[int, Odometry] = {}
    arrays: list[tuple[float, MarkerArray]] = []

    def on_state(msg: Odometry) -> None:
        # then every state already queued: one executor callback per state fell behind the loop on a loaded machine
        # (34 states/s taken while the plant stepped on: none of the last markers' states seen, its queue overflowed)
        while msg is not None:
            states[_stamp(msg.header.stamp)] = msg
            ok, msg = take_queued(state_sub)
            if not ok:
                break

    state_sub = ros_node.create_subscription(Odometry, "/object/state", on_state, 1000)
    sub = ros_node.create_subscription(
        MarkerArray, "/object/markers", lambda m: arrays.append((time.monotonic(), m)), 100
    )
    from_joints: list[MarkerArray] = []  # source joint_states (a real robot's): arm 1's state and its kinematics
    sub_js = ros_node.create_subscription(MarkerArray, "/object/markers_js", from_joints.append, 100)
    marker = start_node("marker_node", parameters={"config": paper, "rate": RATE})
    marker_js = start_node(
        "marker_node",
        parameters={
            "config": paper,
            "rate": RATE,
            "source": "joint_states",
            "markers_topic": "object/markers_js",
            "publish_tf": False,
        },
        ros_args=["-r", "__node:=marker_js"],
        name="marker_js",
    )
    start_node("reference_node", parameters={"config": paper, "move_duration": 3.0, "hold": 60.0, "use_sim_time": True})
    start_node("id_node", parameters={"config": paper, "distribution": "optimal", "use_sim_time": True})
    start_node("plant_node", parameters={"config": paper, "lockstep": True})
    assert ros_node.wait_for_publisher(sub, timeout=TIMEOUT), marker.describe()
    assert ros_node.wait_for_publisher(sub_js, timeout=TIMEOUT), marker_js.describe()

    def with_wrench() -> list:
        return [m for _, m in arrays if any(x.ns == "internal_wrench" for x in m.markers)]

    assert ros_node.wait_for(lambda: len(with_wrench()) >= 3, TIMEOUT), marker.describe()
    cpu0, t0, n0 = _cpu_s(marker.pid), time.monotonic(), len(arrays)
    assert ros_node.wait_for(lambda: time.monotonic() - t0 >= 5.0 and len(arrays) >= n0 + 10, TIMEOUT), (
        marker.describe()
    )
    wall = time.monotonic() - t0
    cpu = (_cpu_s(marker.pid) - cpu0) / wall
    rate = (len(arrays) - n0) / wall
    print(
        f"marker_node: {rate:.2f} MarkerArrays/s (rate {RATE:g} Hz), CPU {100 * cpu:.1f} % of a core, "
        f"{len(states) / max(wall, 1e-9):.0f} object states/s seen by the test over {wall:.1f} s"
    )
    assert rate <= RATE * 1.2 + 0.5, rate  # never above its rate
    assert cpu < 0.25, cpu  # (a subscription callback per 1 kHz state alone costs more)

    checked = 0
    for _, msg in arrays[-10:]:
        by = {(m.ns, m.id): m for m in msg.markers}
        box = by["object", 0]
        assert box.type == Marker.CUBE and box.header.frame_id == "world"
        assert (box.scale.x, box.scale.y, box.scale.z) == pytest.approx(system.obj.box)
        state = states.get(_stamp(box.header.stamp))
        if state is None:  # (the test's own reader may have lost it under load: reliable KEEP_LAST 1000)
            continue
        p = state.pose.pose.position
        q = state.pose.pose.orientation
        pos, quat = np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])
        o = box.pose.orientation
        assert np.allclose([box.pose.position.x, box.pose.position.y, box.pose.position.z], pos, atol=1e-12)
        assert np.allclose(quaternion_to_matrix([o.x, o.y, o.z, o.w]), quaternion_to_matrix(quat), atol=1e-9)
        for k, (p_e, _) in enumerate(grasp_frames(system, pos, quaternion_to_matrix(quat))):
            g = by["grasps", k].pose.position
            assert by["grasps", k].type == Marker.SPHERE and np.allclose([g.x, g.y, g.z], p_e, atol=1e-9)
        force = by.get(("internal_wrench", 0))
        if force is not None:
            assert force.type == Marker.ARROW and len(force.points) == 2
            assert np.allclose([force.points[0].x, force.points[0].y, force.points[0].z], pos, atol=1e-12)
        checked += 1
    assert checked >= 3, (checked, len(states))
    # source joint_states: the box where the plant's object state of the same stamp is (the plant stamps a step's
    # joint states and object state alike; its pose is arm 1's kinematics too)
    assert ros_node.wait_for(lambda: len(from_joints) >= 5, TIMEOUT), marker_js.describe()
    same = 0
    for msg in from_joints[-10:]:
        box = msg.markers[0]
        state = states.get(_stamp(box.header.stamp))
        if state is None:
            continue
        p = state.pose.pose.position
        assert box.header.frame_id == "world"
        assert np.allclose([box.pose.position.x, box.pose.position.y, box.pose.position.z], [p.x, p.y, p.z], atol=1e-9)
        same += 1
    assert same >= 3, same
    # the object moved (the reference's 3 s move): the box is not drawn at one pose only
    xs = {round(m.markers[0].pose.position.y, 9) for _, m in arrays}
    assert len(xs) > 1, xs
    lines = [line for line in (marker.stdout() + marker.stderr()).splitlines() if "tf2_msgs" in line]
    try:
        import tf2_msgs  # noqa: F401
    except ImportError:
        assert len(lines) == 1 and "no /tf" in lines[0], lines
    marker.assert_running()
    marker_js.assert_running()
