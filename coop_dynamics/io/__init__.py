"""Files: trajectory and torque CSVs (:mod:`.csvio`), rosbag2 MCAP bags (:mod:`.recording`), figures
(:mod:`.plotting`) and the progress bar (:mod:`.progress`). No ROS: bags are read and written with
``rosbags``/``mcap``.
"""
