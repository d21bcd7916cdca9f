"""coop_dynamics: closed-chain dynamics of cooperating robot arms holding one object.

Layers, each importing only those above it in this list (test/test_architecture.py checks it):

* ``errors``: the exception types;
* ``model``: the system (arms, links, motors, grasps, object), its YAML/URDF loaders, kinematics;
* ``dynamics``: recursive Gibbs-Appell arm dynamics, object dynamics, the closed chain, the compiled
  kernel, simulation, closed-chain inverse kinematics;
* ``load``: load distribution (zero internal force, optimal, bounded), envelopes, load carrying capacity;
* ``control``: the id_node's ROS-free control logic;
* ``io``: CSV files, rosbag2 MCAP bags, figures;
* ``cli``: the ``coop-dynamics`` command line and the paper's example;
* ``nodes``: the ROS 2 nodes (rclpy; with the ``msg_adapters`` package, the only ROS code).

Everything but ``nodes`` imports numpy, scipy (and for ``io`` rosbags/mcap/matplotlib), never rclpy.
"""

from coop_dynamics.errors import (
    ConfigError,
    CoopDynamicsError,
    LoopClosureError,
    SingularConfigurationError,
    TrajectoryError,
)
from coop_dynamics.model.config import load_system, system_from_dict
from coop_dynamics.model.system import System

__version__ = "0.1.0"
__all__ = [
    "ConfigError",
    "CoopDynamicsError",
    "LoopClosureError",
    "SingularConfigurationError",
    "TrajectoryError",
    "System",
    "load_system",
    "system_from_dict",
    "__version__",
]
