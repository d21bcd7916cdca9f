"""Test and benchmark support of coop_dynamics (not installed, not part of the package).

- :mod:`testing.domain_ids`: ROS domain ids reserved per process (tests and benchmarks never share one);
- :mod:`testing.processes`: the one process harness: where the installed executables are, the started
  processes' environment, start in their own session, output to files, stop (SIGINT to the group, then
  SIGKILL and ``fastdds shm clean``).

``test/ros/launch_utils.py`` (the tests' fixtures) and ``benchmarks/_bench_ros.py`` both build on it; the
repository root must be on ``sys.path`` (test/conftest.py and every benchmark put it there).
"""
