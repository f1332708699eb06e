"""Interfaces (bezier_leap_msgs): every type builds, serializes and deserializes equal (the service
call and topic round trip between two processes: test/ros/test_msgs_between_processes.py)."""
from __future__ import annotations

import array
import importlib
import random

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from conftest import ROOT  # noqa: E402

MSG_DIR = ROOT / "msg_defs"


def _all_types():
    out = []
    for kind in ("msg", "srv", "action"):
        mod = importlib.import_module(f"bezier_leap_msgs.{kind}")
        for f in sorted((MSG_DIR / kind).iterdir()):
            cls = getattr(mod, f.stem)
            if kind == "msg":
                out.append((f"msg/{f.stem}", cls))
            elif kind == "srv":
                out += [(f"srv/{f.stem}.Request", cls.Request), (f"srv/{f.stem}.Response", cls.Response)]
            else:
                out += [(f"action/{f.stem}.Goal", cls.Goal), (f"action/{f.stem}.Result", cls.Result),
                        (f"action/{f.stem}.Feedback", cls.Feedback)]
    return out


ALL_TYPES = _all_types()


def _fill(msg, rng: random.Random, depth: int = 0):
    """Fill every field of a message with random values of its type (recursively)."""
    for name, typ in msg.get_fields_and_field_types().items():
        setattr(msg, name, _value(typ, getattr(msg, name), rng, depth))
    return msg


def _scalar(base: str, rng: random.Random):
    if base == "string":
        return "".join(rng.choice("abcxyz_01 ") for _ in range(rng.randint(0, 12)))
    if base == "boolean":
        return rng.random() < 0.5
    if base in ("double", "float"):
        return rng.uniform(-1e3, 1e3) if base == "double" else float(np.float32(rng.uniform(-10, 10)))
    if base.startswith("uint"):
        return rng.randint(0, 2 ** min(int(base[4:]) if base[4:] else 8, 31) - 1)
    if base.startswith("int"):
        return rng.randint(-100, 100)
    if base == "octet":
        return bytes([rng.randint(0, 255)])
    raise KeyError(base)


def _value(typ: str, current, rng: random.Random, depth: int):
    if typ.startswith("sequence<"):
        inner = typ[len("sequence<"):-1]
        n = rng.randint(0, 3 if "/" in inner else 6)
        vals = [_value(inner, None, rng, depth + 1) for _ in range(n)]
        return _as_array(inner, vals, current)
    if typ.endswith("]"):
        inner, n = typ[:-1].split("[")
        vals = [_value(inner, None, rng, depth + 1) for _ in range(int(n))]
        if isinstance(current, np.ndarray):
            return np.array(vals, dtype=current.dtype)
        return vals
    if "/" in typ:
        pkg, name = typ.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
        return _fill(cls(), rng, depth + 1)
    return _scalar(typ, rng)


def _as_array(inner: str, vals, current):
    if isinstance(current, array.array):
        return array.array(current.typecode, vals)
    return vals


@pytest.mark.parametrize("name,cls", ALL_TYPES, ids=[n for n, _ in ALL_TYPES])
def test_type_roundtrips_through_cdr(name, cls):
    rng = random.Random(hash(name) & 0xFFFF)
    for _ in range(5):
        msg = _fill(cls(), rng)
        data = serialize_message(msg)
        back = deserialize_message(data, cls)
        assert back == msg, name  # (bytes may differ: CDR alignment padding is not initialized)


def test_every_definition_is_generated():
    defined = {f"{k}/{f.stem}" for k in ("msg", "srv", "action") for f in (MSG_DIR / k).iterdir()}
    generated = {n.split(".")[0] for n, _ in ALL_TYPES}
    assert defined == generated
    assert {"msg/BezierCurve", "msg/ContactPhase", "msg/Trajectory", "msg/JointCommand",
            "msg/ControllerState", "srv/PlanTrajectory", "action/Plan"} <= defined


def test_field_comments_give_units():
    # every numeric field of the robot-facing messages documents its unit or layout
    for f in (MSG_DIR / "msg").iterdir():
        for line in f.read_text().splitlines():
            code = line.split("#")[0].strip()
            if not code or "=" in code:
                continue
            typ, field = code.split()[:2]
            if typ.startswith("float64") and field not in ("coefficients",):
                assert "#" in line, f"{f.name}: field '{field}' has no comment (units)"
