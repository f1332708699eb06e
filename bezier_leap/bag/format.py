"""Constants of the bag format: the rosbag2 "mcap" storage (metadata version 9, ROS 2 Jazzy)
and the MCAP records the scanner reads (docs/recording.md describes the layout)."""
from __future__ import annotations

METADATA_VERSION = 9
STORAGE_ID = "mcap"
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "bezier_leap 0.1.0 (mcap python writer)"
METADATA_FILE = "metadata.yaml"
#: a chunk is closed (and handed to the OS) at the latest after this long [s] ...
DEFAULT_CHUNK_INTERVAL_S = 0.2
#: ... or when it holds this many bytes
DEFAULT_CHUNK_BYTES = 256 * 1024
#: metadata.yaml is rewritten at most this often while recording [s]
DEFAULT_METADATA_INTERVAL_S = 1.0
DELIMITER = "=" * 80 + "\n"
#: RMW_DURATION_INFINITE as (sec, nsec), what the rmw reports for "no deadline" etc.
INFINITE = (9223372036, 854775807)
ORIG_SUFFIX = ".orig"

MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F

# Bounds on bag input (a bag may come from anywhere: these keep `bag info`/`bag recover` and the
# readers from being made to allocate without limit). Far above what rosbag2 or this writer make.
#: metadata.yaml larger than this is refused [bytes]
METADATA_MAX_BYTES = 16 * 1024 * 1024
#: a channel's offered_qos_profiles text larger than this is ignored [bytes]
QOS_TEXT_MAX_BYTES = 1024 * 1024
#: a chunk's declared uncompressed size and its actual decompressed output are capped at this,
#: and a record longer than this is skipped instead of read into memory [bytes]
MAX_CHUNK_BYTES = 64 * 1024 * 1024
