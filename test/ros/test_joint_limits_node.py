"""Issue 20 item 3 on the node: a reference whose joint trajectory leaves a joint's position limits is
refused by the installed id_node (diagnostics ERROR naming the joint, an ERROR line), and the previous
reference stays the one followed.

Two Pandas (``config/two_pandas.yaml``, limits from the URDF's ``<limit lower upper>``): lowering the box
30 cm turns each wrist (joint 6) past its 215 deg stop, as ``test_inverse_kinematics`` shows offline.
"""

from __future__ import annotations

import launch_utils
import numpy as np
import pytest
from test_id_node import (  # helpers only (no fixtures): the same client as the id_node tests
    RELIABLE_STATES,
    UNGUARDED,
    IdNodeClient,
    oracle,
    path_of,
    sample_args,
    trajectory_reference,
)

from coop_dynamics.dynamics.inverse_kinematics import JointLimitError, closed_chain_ik
from coop_dynamics.model.config import load_system
from coop_dynamics.model.kinematics import object_pose
from coop_dynamics.model.rotations import matrix_to_quaternion
from msg_adapters import ObjectReference


@pytest.mark.timeout(180)
def test_a_reference_through_a_pandas_joint_stop_is_refused_naming_the_joint(start_node, ros_node, paths, defaults):
    config = launch_utils.share_path("config", "two_pandas.yaml")
    system = load_system(str(config))
    through = trajectory_reference(system, dp=(0.0, 0.0, -0.3), dtheta=0.0, duration=1.0, dt=0.01)
    with pytest.raises(JointLimitError) as offline:  # the library's own answer, the one the node must give
        closed_chain_ik(system, path_of(through))
    joint = offline.value.joint
    assert joint.endswith("panda_joint6")

    proc = start_node(
        "id_node",
        ros_args=["--params-file", str(paths["params"]), "-p", f"config:={config}", *UNGUARDED, *RELIABLE_STATES],
        parameters={"input_timeout": 30.0},  # single sets, far apart
    )
    node = IdNodeClient(ros_node, system, proc)
    node.wait_connected()
    q = system.initial_positions
    dq = np.zeros_like(q)
    p0, r0 = object_pose(system, q)
    good = ObjectReference.setpoint(p0 + np.array([0.0, 0.0, -0.005]), matrix_to_quaternion(r0))
    node.publish_reference(good)
    node.status("reference", lambda v: v.get("accepted") == "setpoint", timeout=60.0)

    node.publish_reference(through)
    values = node.status("reference", lambda v: int(v.get("rejected.reference.ik", 0)) >= 1, timeout=60.0)
    assert values["_level"] == 2, values  # ERROR
    assert joint in values["ik_error"] and "upper limit" in values["ik_error"], values
    assert values.get("accepted") == "setpoint", values  # the previous reference stays
    assert "closed-chain IK failed" in proc.stderr() and joint in proc.stderr(), proc.describe()

    # ... and is the one followed: the command is the oracle controller's for the setpoint
    expected = oracle(system, defaults).step(q, dq, *sample_args(good, 0.0)).result.tau
    before = node.command_counts()
    node.publish_set(q, dq, 5.0)
    np.testing.assert_allclose(node.wait_commands(before, timeout=30.0), expected, rtol=0, atol=1e-9)
    proc.assert_running()
