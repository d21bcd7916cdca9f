"""Files: trajectory and torque CSVs (:mod:`.csvio`); rosbag2 MCAP bags: message definitions, type
hashes and QoS (:mod:`.bag_schema`), writing (:mod:`.bag_writer`), reading (:mod:`.bag_reader`) and
recovering interrupted recordings (:mod:`.bag_recover`); recordings (CSV or bag) as joint
trajectories (:mod:`.recorded_trajectory`); the figures' arrays (:mod:`.figure_arrays`) and their
drawing (:mod:`.figures`); the progress bar (:mod:`.progress`). No ROS: bags are read and written
with ``rosbags``/``mcap``.
"""
