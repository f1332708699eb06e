"""Offered QoS profiles in rosbag2's version-9 YAML form (what metadata.yaml and the MCAP channel
metadata ``offered_qos_profiles`` hold); also reads the integer enums of older bags."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import yaml

from .errors import BagError
from .format import QOS_TEXT_MAX_BYTES
from bezier_leap.safe_yaml import YamlInputError, load_yaml


@dataclass(frozen=True)
class QosProfile:
    """An offered QoS profile, in rosbag2's version-9 YAML vocabulary (rmw ``*_to_str`` names).

    Durations are (sec, nsec); (0, 0) means "unspecified" and :data:`INFINITE` "infinite".
    """

    history: str = "keep_last"          # keep_last | keep_all | system_default | unknown
    depth: int = 10
    reliability: str = "reliable"       # reliable | best_effort | system_default | best_available
    durability: str = "volatile"        # volatile | transient_local | system_default | best_available
    deadline: tuple[int, int] = (0, 0)
    lifespan: tuple[int, int] = (0, 0)
    liveliness: str = "automatic"       # automatic | manual_by_topic | system_default | best_available
    liveliness_lease_duration: tuple[int, int] = (0, 0)
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        def d(t: tuple[int, int]) -> dict[str, int]:
            return {"sec": int(t[0]), "nsec": int(t[1])}

        return {"history": self.history, "depth": int(self.depth), "reliability": self.reliability,
                "durability": self.durability, "deadline": d(self.deadline), "lifespan": d(self.lifespan),
                "liveliness": self.liveliness, "liveliness_lease_duration": d(self.liveliness_lease_duration),
                "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "offered_qos_profiles[]") -> "QosProfile":
        """A profile from its YAML form (version 9 names, or the integer enums of versions <= 8).

        Raises BagError naming the field (``where``.depth ...) for a wrong type or range: the
        text comes from a bag file, so it is checked like any other input.
        """
        if not isinstance(d, Mapping):
            raise BagError(f"{where}: expected a mapping, got {type(d).__name__}")

        def integer(v: Any, key: str, lo: int, hi: int) -> int:
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise BagError(f"{where}.{key}: expected an integer in [{lo}, {hi}], got {_short(v)}")
            return v

        def t(key: str) -> tuple[int, int]:
            v = d.get(key)
            if v is None:
                return (0, 0)
            if not isinstance(v, Mapping):
                raise BagError(f"{where}.{key}: expected a mapping {{sec, nsec}}, got {_short(v)}")
            return (integer(v.get("sec", 0), f"{key}.sec", 0, _I64), integer(v.get("nsec", 0), f"{key}.nsec", 0, _I64))

        def s(key: str, names: Sequence[str], default: str) -> str:
            v = d.get(key)
            # version <= 8 bags store enum integers (the rmw enum order)
            if v is None:
                return default
            if isinstance(v, bool):
                raise BagError(f"{where}.{key}: expected a name or an enum integer, got {_short(v)}")
            if isinstance(v, int):
                return names[v] if 0 <= v < len(names) else "unknown"
            if not isinstance(v, str) or len(v) > 64:
                raise BagError(f"{where}.{key}: expected a name or an enum integer, got {_short(v)}")
            return v

        avoid = d.get("avoid_ros_namespace_conventions", False)
        if not isinstance(avoid, (bool, int)) or avoid not in (0, 1):
            raise BagError(f"{where}.avoid_ros_namespace_conventions: expected true/false, got {_short(avoid)}")
        depth = d.get("depth", 0)
        return cls(
            history=s("history", ("system_default", "keep_last", "keep_all"), "keep_last"),
            depth=0 if depth is None else integer(depth, "depth", 0, _U32),
            reliability=s("reliability", ("system_default", "reliable", "best_effort"), "reliable"),
            durability=s("durability", ("system_default", "transient_local", "volatile"), "volatile"),
            deadline=t("deadline"), lifespan=t("lifespan"),
            liveliness=s("liveliness", ("system_default", "automatic", "manual_by_node", "manual_by_topic"),
                         "automatic"),
            liveliness_lease_duration=t("liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(avoid),
        )


_I64 = (1 << 63) - 1
_U32 = (1 << 32) - 1   # the rmw history depth is a size_t; no bag stores more than this


def _short(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def qos_list(profiles: Iterable[QosProfile | Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Profiles (objects or dicts of any version) as version-9 dicts. Raises BagError for a
    malformed dict (naming the field)."""
    return [p.to_dict() if isinstance(p, QosProfile)
            else QosProfile.from_dict(p, f"offered_qos_profiles[{i}]").to_dict() for i, p in enumerate(profiles)]


def qos_yaml(qos: list[dict[str, Any]]) -> str:
    """The YAML text of the MCAP channel metadata ``offered_qos_profiles`` ("[]" for none)."""
    return yaml.safe_dump(qos, sort_keys=False, default_flow_style=False) if qos else "[]"


def parse_qos_text(text: str) -> list[dict[str, Any]]:
    """:func:`qos_yaml` read back, strictly: the version-9 dicts, or BagError / YamlInputError
    (one line) for text that is not a list of well-formed profiles. Bounded like all bag YAML."""
    if not text:
        return []
    items = load_yaml(text, QOS_TEXT_MAX_BYTES)
    if items is None:
        return []
    if not isinstance(items, list):
        raise BagError(f"offered_qos_profiles: expected a list of profiles, got {type(items).__name__}")
    return qos_list(items)


def parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    """:func:`qos_yaml` read back, leniently (for an MCAP channel's metadata): text that is not
    a list of well-formed profiles gives ``[]`` (QoS unknown), never an exception."""
    try:
        return parse_qos_text(text)
    except (BagError, YamlInputError):
        return []
