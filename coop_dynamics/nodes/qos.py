"""The QoS of the team's topics (plant_node, id_node, the latched reference and robot description, the
benchmarks' helpers): reliable streams and their writers' histories."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def reliable_qos(depth: int, latched: bool = False) -> QoSProfile:
    """Reliable, keep-last ``depth``; transient local (a late joiner still gets the last ``depth``) if ``latched``."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


#: Reliable, volatile, keep-last 10: what the nodes subscribe with (commands, diagnostics, ...).
STREAM_QOS = reliable_qos(10)
#: The same with a writer history of 1000: a reliable KEEP_LAST writer drops its oldest sample
#: when the history is full, acknowledged or not, so with depth 10 a subscriber whose middleware
#: thread fell 10 steps behind (a recorder or test process on a loaded machine; the plant runs
#: ~1 kHz in lockstep) lost states, and a recorder 10 sets behind lost commands. Depth is not part
#: of QoS matching: subscribers are unaffected.
PUBLISH_QOS = reliable_qos(1000)
