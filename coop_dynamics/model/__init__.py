"""What the system is: arms, links, motors, grasps and the object (:mod:`.system`), read from YAML
(:mod:`.config`) or URDF (:mod:`.urdf`), and where it is (:mod:`.kinematics`, :mod:`.rotations`).

The bottom layer: imports numpy and :mod:`coop_dynamics.errors` only.
"""
