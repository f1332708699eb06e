"""Loading YAML from outside the process with bounds (a bag's ``metadata.yaml`` and its MCAP
channels' QoS text, the planner's task files, task specs and override values): no anchors or
aliases (an alias "bomb" expands a few KB into billions of nodes once anything walks it; the
first anchor is refused while parsing, before anything is composed), no explicit tags, a
nesting-depth limit (PyYAML composes recursively: deep nesting would be a RecursionError) and a
size limit. Every failure is a :class:`YamlInputError` with one line
naming the place in the text."""
from __future__ import annotations

from typing import Any

import yaml
from yaml.events import AliasEvent, CollectionStartEvent, ScalarEvent

#: nesting deeper than this is refused (rosbag2's metadata.yaml nests 6 levels)
MAX_DEPTH = 32


class YamlInputError(ValueError):
    """YAML text refused: syntax, an anchor or alias, a tag, too deep, too large, or an unusable value."""


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that refuses anchors, aliases and explicit tags and limits the nesting depth."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D102 - PyYAML hook
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            raise YamlInputError(f"YAML aliases are not accepted (alias *{event.anchor}{_where(event)})")
        if isinstance(event, (ScalarEvent, CollectionStartEvent)) and event.anchor is not None:
            raise YamlInputError(f"YAML anchors are not accepted (anchor &{event.anchor}{_where(event)})")
        if isinstance(event, (ScalarEvent, CollectionStartEvent)) and event.tag not in (None, "!"):
            raise YamlInputError(f"YAML tags are not accepted (tag {event.tag}{_where(event)})")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise YamlInputError(f"YAML nested deeper than {MAX_DEPTH} levels{_where(event)}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _where(event: Any) -> str:
    mark = getattr(event, "start_mark", None)
    return f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""


def load_yaml(text: str, max_bytes: int) -> Any:
    """Parse one YAML document with the bounds above; ``max_bytes`` bounds the text [bytes].

    Raises YamlInputError (one line) for anything refused or unparsable.
    """
    if not isinstance(text, str):
        raise YamlInputError(f"expected YAML text, got {type(text).__name__}")
    if len(text) > max_bytes:
        raise YamlInputError(f"YAML text of {len(text)} characters exceeds the limit of {max_bytes}")
    loader = None
    try:
        loader = _BoundedLoader(text)  # the reader checks the characters here
        return loader.get_single_data()
    except YamlInputError:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise YamlInputError(f"not valid YAML: {exc.problem or exc.context}{where}") from None
    except yaml.YAMLError as exc:
        raise YamlInputError(f"not valid YAML: {' '.join(str(exc).split())}") from None
    except (ValueError, OverflowError, RecursionError) as exc:
        # e.g. an integer of more digits than Python converts (int max_str_digits)
        raise YamlInputError(f"unusable YAML value: {' '.join(str(exc).split())[:200]}") from None
    finally:
        if loader is not None:
            loader.dispose()
