"""The id_node's ROS-free logic: the per-message control step (:mod:`.controller`).

Imports the layers below (model, dynamics, load); no ROS.
"""
