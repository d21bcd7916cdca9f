"""Lockstep start (issue 25): state 0 is answered by every arm or sent again; no start order freezes.

A lockstep plant started after id_node without ``wait_for_subscribers`` froze in state 0 in 1 of 17
starts, when only one arm's first command arrived (the other lost while id_node's publisher matched
the new plant): the plant stopped republishing state 0 at the first command of any arm.

* one arm's answer only: state 0 goes out again until both have answered, and the run goes on;
* 50 plants started one after the other after one installed id_node, in this process (one rclpy
  context: a new plant's endpoints are matched by the running participants, as a plant process started
  after id_node is), each run to its end.
"""

from __future__ import annotations

import time

import numpy as np
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_plant_node import DT_NS, PlantClient, start_plant

TIMEOUT = 15.0
STARTS = 50
STEPS = 10  # lockstep steps of each start


def test_state_0_answered_by_one_arm_only_is_sent_again(start_node, ros_node, paper, system):
    proc = start_plant(start_node, paper)  # republish_period 0.2 s, no wait_for_subscribers
    plant = PlantClient(ros_node, system, proc)
    plant.wait_connected()
    plant.wait_state(0)
    tau = np.array([0.3, -0.05, 0.01, -0.12, 0.02, 0.0])
    plant.pubs[0].publish(Float64MultiArray(data=tau[:3].tolist()))  # arm 2's first answer is lost
    n = len(plant.joint_states["arm1"][0])
    assert ros_node.wait_for(lambda: len(plant.joint_states["arm1"][0]) >= n + 2, TIMEOUT), (
        "state 0 was not sent again after one arm answered\n" + proc.describe()
    )
    assert DT_NS not in plant.joint_states["arm1"]  # no step on a partial set
    plant.command(tau)  # both arms answer the state 0 sent again
    plant.wait_state(DT_NS)
    plant.run_lockstep(tau, 3)
    proc.assert_running()


def test_fifty_plants_started_after_id_node_all_run(start_node, ros_node, paths):
    """Each start: a new lockstep plant (no wait_for_subscribers) in this process, after the id_node
    process is up; it must reach its last state. Start times move on by 0.5 s (the id_node sees one
    stream that restarts, within max_stamp_jump)."""
    from rclpy.parameter import Parameter

    from coop_dynamics.nodes.plant_node import PlantNode

    proc = start_node("id_node", ros_args=["--params-file", str(paths["params"]), "-p", f"config:={paths['paper']}"])
    assert proc.wait_for_output("ready:", timeout=60), proc.describe()
    frozen, republished, t0 = [], 0, time.monotonic()
    for i in range(STARTS):
        start = 0.5 * i
        plant = PlantNode(
            parameter_overrides=[
                Parameter("config", value=str(paths["paper"])),
                Parameter("lockstep", value=True),
                Parameter("start_time", value=start),
                Parameter("duration", value=STEPS * 1e-3),
                Parameter("diagnostics_period", value=5.0),
            ],
            context=ros_node.context,
        )
        ros_node.executor.add_node(plant)
        try:
            if not ros_node.wait_for(lambda: plant.finished, TIMEOUT):
                frozen.append((i, plant.k))
            republished += plant.state0_republished
        finally:
            ros_node.executor.remove_node(plant)
            plant.destroy_node()
    print(f"{STARTS} starts in {time.monotonic() - t0:.1f} s; state 0 sent again {republished} times")
    assert not frozen, f"starts frozen (start, state): {frozen}\n" + proc.describe()
    proc.assert_running()
