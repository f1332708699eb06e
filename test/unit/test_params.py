"""Node parameter tables (node_kit.params): validation names the parameter, the generated docs are
current, and the tables agree with the nodes' YAML files."""
from __future__ import annotations

from pathlib import Path

import pytest

from bezier_leap.cli import params as params_cli
from controller_node.gains import gains_from_dict, load_config
from controller_node.params import PARAMS as CONTROLLER_PARAMS, gain_params
from hw_bridge.params import PARAMS as BRIDGE_PARAMS, load_bridge_config
from node_kit.params import ParamError, ParamSpec, validate_values

ROOT = Path(__file__).resolve().parents[2]


def test_docs_parameters_md_is_generated_from_the_tables():
    assert (ROOT / "docs" / "parameters.md").read_text() == params_cli.markdown(), \
        "docs/parameters.md is stale: run `bezier_leap params --markdown > docs/parameters.md`"


def test_validation_names_the_parameter_and_the_bound():
    table = (ParamSpec("rate_hz", 4000.0, "[Hz]", 10.0, 20000.0), ParamSpec("mode", "a", "m", choices=("a", "b")),
             ParamSpec("n", 1, "count", 0, 5), ParamSpec("on", True, "flag"), ParamSpec("names", [""], "list"))
    assert validate_values(table, {"rate_hz": 100}) == {"rate_hz": 100.0, "mode": "a", "n": 1, "on": True,
                                                         "names": [""]}
    for values, text in (({"rate_hz": 1e6}, r"rate_hz: 1000000.0 outside \[10.0, 20000.0\]"),
                         ({"rate_hz": float("nan")}, "rate_hz: expected a finite number"),
                         ({"rate_hz": "fast"}, "rate_hz: expected a number"),
                         ({"mode": "c"}, "mode: 'c' is not one of a, b"),
                         ({"n": 2.5}, "n: expected an integer"),
                         ({"n": True}, "n: expected an integer"),
                         ({"on": 1}, "on: expected true/false"),
                         ({"names": ["x", 3]}, "names: expected a list of strings"),
                         ({"typo": 1}, "unknown parameter 'typo'")):
        with pytest.raises(ParamError, match=text):
            validate_values(table, values)


def test_the_yaml_files_hold_only_known_parameters_within_range():
    cfg = load_config()
    ctl = {k: v for k, v in cfg.items() if k not in ("gains", "law", "task_law")}
    validate_values(CONTROLLER_PARAMS, ctl)
    # the per-task law options are law rows (names, ranges) of the tasks the file lists
    task_law = {f"task_law.{t}.{k}": v for t, sec in cfg["task_law"].items() for k, v in sec.items()}
    assert task_law
    validate_values(gain_params(gains_from_dict(cfg)), task_law)
    assert set(load_bridge_config()) == {p.name for p in BRIDGE_PARAMS}
