"""Offered QoS profiles in rosbag2's version-9 YAML form (what metadata.yaml and the MCAP channel
metadata ``offered_qos_profiles`` hold); also reads the integer enums of older bags."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import yaml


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
    def from_dict(cls, d: Mapping[str, Any]) -> "QosProfile":
        def t(v: Any) -> tuple[int, int]:
            return (int(v.get("sec", 0)), int(v.get("nsec", 0))) if isinstance(v, Mapping) else (0, 0)

        def s(v: Any, names: Sequence[str], default: str) -> str:
            # version <= 8 bags store enum integers (the rmw enum order)
            if isinstance(v, bool) or v is None:
                return default
            if isinstance(v, int):
                return names[v] if 0 <= v < len(names) else "unknown"
            return str(v)

        return cls(
            history=s(d.get("history"), ("system_default", "keep_last", "keep_all"), "keep_last"),
            depth=int(d.get("depth", 0) or 0),
            reliability=s(d.get("reliability"), ("system_default", "reliable", "best_effort"), "reliable"),
            durability=s(d.get("durability"), ("system_default", "transient_local", "volatile"), "volatile"),
            deadline=t(d.get("deadline")), lifespan=t(d.get("lifespan")),
            liveliness=s(d.get("liveliness"), ("system_default", "automatic", "manual_by_node", "manual_by_topic"),
                         "automatic"),
            liveliness_lease_duration=t(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
        )


def qos_list(profiles: Iterable[QosProfile | Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Profiles (objects or dicts of any version) as version-9 dicts."""
    return [p.to_dict() if isinstance(p, QosProfile) else QosProfile.from_dict(p).to_dict() for p in profiles]


def qos_yaml(qos: list[dict[str, Any]]) -> str:
    """The YAML text of the MCAP channel metadata ``offered_qos_profiles`` ("[]" for none)."""
    return yaml.safe_dump(qos, sort_keys=False, default_flow_style=False) if qos else "[]"


def parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    """:func:`qos_yaml` read back, leniently: unreadable text gives ``[]``."""
    if not text:
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return qos_list(items) if isinstance(items, list) and all(isinstance(x, Mapping) for x in items) else []
