"""The ``coop-dynamics`` command line (:mod:`.main`), its ``bag`` subcommands (:mod:`.bag`), its ``plot``
command (:mod:`.plot`) and the paper's example end to end (:mod:`.paper`). The top layer of the library:
imports everything below, no ROS.
"""
