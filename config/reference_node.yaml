# reference_node parameters (reference_node --ros-args --params-file config/reference_node.yaml).
# Changing any of them at run time (ros2 param set) rebuilds and republishes /object/reference.
# /**: every node that reads the file, whatever its name or namespace (/**/reference_node: this node only).
/**:
  ros__parameters:
    config: ""                     # system YAML; "" = the installed config/paper.yaml
    mode: point_to_point           # point_to_point | paper_forward
    displacement: [0.0, -0.01, 0.0]  # point_to_point: move of the object's centre, m, world axes
    rotation: [0.0, 0.0, 0.05]     # point_to_point: rotation vector, rad, world axes
    move_duration: 1.0             # point_to_point: quintic move, s
    hold: 0.5                      # point_to_point: at rest at the goal, s
    sample_dt: 0.01                # s between trajectory points
    duration: 2.0                  # paper_forward: length of the paper's forward run, s
    cache_dir: ""                  # paper_forward cache; "" = <tmp>/coop_dynamics_cache
    start_time: 0.0                # header.stamp, s; 0 = start when the controller first sees it
    fastest_payload: 0.0           # point_to_point: > 0 = the fastest timing of the move for this payload, kg
    fastest_method: zero_internal  # zero_internal | optimal | best (fastest_payload's distribution)
