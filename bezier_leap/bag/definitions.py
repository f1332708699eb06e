"""Message definitions (``ros2msg`` schema text) and RIHS01 type hashes of installed ROS types,
read from the interface packages' ``share/<pkg>/msg`` files (no ROS import needed)."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from .errors import UnknownTypeError
from .format import DELIMITER


def normalize_type(msgtype: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type`` (the rosbag2 / rclpy spelling)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and all(parts):
        return msgtype.strip()
    raise UnknownTypeError(f"not a ROS message type name: {msgtype!r} (expected pkg/msg/Type)")


def _prefixes() -> list[Path]:
    """Install prefixes to search for ``share/<pkg>/msg``: AMENT_PREFIX_PATH, then this Python's
    prefix (the venv, where the ROS wheels and bezier_leap_msgs are installed)."""
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix, sys.base_prefix]:
        if p and Path(p) not in out and (Path(p) / "share").is_dir():
            out.append(Path(p))
    return out


def _interface_file(pkg: str, kind: str, name: str, ext: str) -> Path | None:
    for prefix in _prefixes():
        f = prefix / "share" / pkg / kind / f"{name}{ext}"
        if f.is_file():
            return f
    return None


_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}


def _msg_dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text as ``pkg/Type`` (how rosbag2 names them)."""
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        # strip array/bounded suffixes: float64[7], Foo[<=3], string<=10
        base = token.split("[", 1)[0].split("<=", 1)[0]
        if not base or base in _PRIMITIVES or "=" in base:
            continue
        if "/" not in base:
            base = "std_msgs/Header" if base == "Header" else f"{package}/{base}"
        deps.add(base)
    return deps


_DEF_CACHE: dict[str, str] = {}


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` schema text of a message type: its .msg file, then every dependency
    (recursively, each once) after a ``====...====\\nMSG: pkg/Type`` delimiter, exactly the
    layout rosbag2's LocalMessageDefinitionSource writes.

    Raises UnknownTypeError naming the type and the searched prefixes if a definition is missing.
    """
    full = normalize_type(msgtype)
    if full in _DEF_CACHE:
        return _DEF_CACHE[full]
    seen: set[str] = set()

    def load(pkg: str, name: str) -> tuple[str, set[str]]:
        f = _interface_file(pkg, "msg", name, ".msg")
        if f is None:
            searched = ", ".join(str(p / "share") for p in _prefixes()) or "(no prefixes)"
            raise UnknownTypeError(
                f"no message definition for {pkg}/msg/{name}: {pkg}/msg/{name}.msg not found under {searched} "
                f"(is the interface package installed? set AMENT_PREFIX_PATH)")
        text = f.read_text()
        return text, _msg_dependencies(text, pkg)

    def append(pkg: str, name: str, depth: int) -> str:
        if depth > 50:
            raise UnknownTypeError(f"message definition of {full} nests too deeply (recursive type?)")
        text, deps = load(pkg, name)
        for dep in sorted(deps):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split("/")
            text += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dpkg, dname, depth + 1)
        return text

    pkg, _, name = full.split("/")
    out = append(pkg, name, 0)
    _DEF_CACHE[full] = out
    return out


def type_description_hash(msgtype: str) -> str:
    """The RIHS01 type hash of an installed type (from ``share/<pkg>/msg/<Type>.json``, which
    rosidl generates), or "" if unknown. The recorder prefers the hash the graph reports."""
    try:
        pkg, kind, name = normalize_type(msgtype).split("/")
    except UnknownTypeError:
        return ""
    f = _interface_file(pkg, kind, name, ".json")
    if f is None:
        return ""
    try:
        for entry in json.loads(f.read_text()).get("type_hashes", []):
            if entry.get("type_name") == f"{pkg}/{kind}/{name}":
                return str(entry.get("hash_string", ""))
    except (OSError, ValueError, AttributeError):
        pass
    return ""
