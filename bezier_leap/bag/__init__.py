"""rosbag2-compatible MCAP bags, ROS-free: writing (crash-safe), lenient recovery, reading, info.

Messages are handled as serialized CDR bytes; decoding goes through ``mcap-ros2-support`` with the
definitions stored in the bag itself. The recorder node feeds :class:`BagWriter` from its
subscriptions. The layout, crash safety and recovery: docs/recording.md. Times are nanoseconds
since the Unix epoch.

Modules: :mod:`.format` (constants and input bounds), :mod:`.errors`, :mod:`.definitions`
(message definitions and type hashes), :mod:`.qos`, :mod:`bezier_leap.safe_yaml` (bounded YAML),
:mod:`.metadata` (metadata.yaml, checked field by field), :mod:`.writer`, :mod:`.scanner` (the
lenient front-to-back reader, bounded decompression), :mod:`.recovery`, :mod:`.reader`
(``read_bag``, ``bag_info``).
"""
from __future__ import annotations

from .definitions import message_definition, normalize_type, type_description_hash
from .errors import BagCorruptError, BagError, BagExistsError, BagMetadataError, BagWriteError, UnknownTypeError
from .format import MAGIC
from .metadata import TopicInfo
from .qos import QosProfile
from .reader import BagInfo, BagMessage, bag_info, read_bag
from .recovery import RecoverResult, recover_bag
from .writer import BagWriter

__all__ = [
    "BagError",
    "BagExistsError",
    "BagCorruptError",
    "BagMetadataError",
    "BagWriteError",
    "UnknownTypeError",
    "QosProfile",
    "BagWriter",
    "BagMessage",
    "BagInfo",
    "TopicInfo",
    "RecoverResult",
    "MAGIC",
    "message_definition",
    "type_description_hash",
    "normalize_type",
    "recover_bag",
    "read_bag",
    "bag_info",
]
