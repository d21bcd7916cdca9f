"""coop_dynamics: closed-chain dynamics of cooperating robot arms holding one object.

The core (this package's modules except ``nodes``, ``recording``) imports numpy and scipy only:
model, kinematics, recursive Gibbs-Appell arm dynamics, object dynamics, the closed chain,
load distribution (zero internal force / optimal), load carrying capacity, trajectories and
simulation. ROS glue lives in ``coop_dynamics.nodes`` and the ``msg_adapters`` package.
"""
from .errors import ConfigError, CoopDynamicsError, LoopClosureError, SingularConfigurationError, TrajectoryError
from .model import System, load_system, system_from_dict

__version__ = "0.1.0"
__all__ = ["ConfigError", "CoopDynamicsError", "LoopClosureError", "SingularConfigurationError", "TrajectoryError",
           "System", "load_system", "system_from_dict", "__version__"]
