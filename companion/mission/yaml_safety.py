"""Safe reading of a mission file's YAML into a raw mapping and its line map.

The text is read with a hardened :class:`yaml.SafeLoader`: the node tree is composed
and turned into Python values here, so that every key path keeps its line number
(the :data:`~companion.mission.problems.LineMap`), duplicate keys are caught, and
aliases / merge keys (the "billion laughs" vector) are refused before anything is
expanded. File size (:data:`MAX_FILE_BYTES`) and nesting depth (:data:`MAX_DEPTH`)
are capped (``docs/spec/mission-format.md``). Nothing here checks the mission's
content: that is :mod:`companion.mission.validation`.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from companion.mission.problems import (
    LineMap,
    MissionError,
    Problem,
    RawMission,
    Reporter,
    format_key_path,
)

__all__ = ["MAX_DEPTH", "MAX_FILE_BYTES", "load_raw", "parse_raw_text", "read_text"]

MAX_FILE_BYTES = 1024 * 1024  # 1 MiB
MAX_DEPTH = 32  # nesting levels of mappings / lists

_TAG = "tag:yaml.org,2002:"
_SCALAR_TAGS = {_TAG + t for t in ("str", "int", "float", "bool", "null")}
_TOP_LEVEL_MESSAGE = "the top level must be a mapping of keys (name:, vehicles:, target:...)"


class _AliasNode(yaml.Node):
    """Stands in for ``*alias``: the alias is reported, never expanded."""

    id = "alias"


class _DepthError(Exception):
    def __init__(self, line: int) -> None:
        super().__init__(line)
        self.line = line


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader whose composer refuses to expand aliases and caps nesting depth."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            event = self.get_event()
            return _AliasNode("alias", event.anchor, event.start_mark, event.end_mark)
        if self._depth >= MAX_DEPTH and self.check_event(
            yaml.MappingStartEvent, yaml.SequenceStartEvent
        ):
            raise _DepthError(self.peek_event().start_mark.line + 1)
        self._depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


# YAML 1.1 (PyYAML) reads ``1e-3`` and ``1.5e3`` as strings; YAML 1.2 and users read
# them as numbers. Resolve them as floats (on this loader class only).
_StrictLoader.add_implicit_resolver(
    _TAG + "float",
    re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


class _Converter:
    """Turns a composed node tree into plain values, recording each key path's line."""

    def __init__(self, loader: _StrictLoader, report: Reporter) -> None:
        self.loader = loader
        self.report = report
        self.lines = report.lines
        self.aliases: list[tuple[list[str | int], yaml.Node]] = []

    def alias(self, parts: list[str | int], node: yaml.Node) -> None:
        """Remember an alias; only the first one is reported (with the total count)."""
        self.aliases.append((parts, node))

    def finish(self) -> None:
        """Report the aliases seen (once, however many there are)."""
        if self.aliases:
            parts, node = self.aliases[0]
            more = len(self.aliases) - 1
            extra = f"; {more} more in the file" if more else ""
            msg = f"aliases are not allowed (*{node.value}{extra})"
            self.report(parts, msg, line=node.start_mark.line + 1)

    def value(self, node: yaml.Node, parts: list[str | int]) -> Any:
        if isinstance(node, _AliasNode):
            self.alias(parts, node)
            return None
        if isinstance(node, yaml.MappingNode):
            if node.tag != _TAG + "map":
                self.report(parts, f"unsupported YAML tag {node.tag!r}")
                return None
            return self.mapping(node, parts)
        if isinstance(node, yaml.SequenceNode):
            if node.tag != _TAG + "seq":
                self.report(parts, f"unsupported YAML tag {node.tag!r}")
                return None
            out = []
            for i, item in enumerate(node.value):
                self.lines[format_key_path([*parts, i])] = item.start_mark.line + 1
                out.append(self.value(item, [*parts, i]))
            return out
        if node.tag == _TAG + "timestamp":
            return str(node.value)  # a date-like name stays the text it was written as
        if node.tag not in _SCALAR_TAGS:
            self.report(parts, f"unsupported YAML tag {node.tag!r}")
            return None
        try:
            return self.loader.construct_object(node)
        except (ValueError, OverflowError, yaml.YAMLError):
            self.report(parts, "value cannot be read (number too long?)")
            return None

    def mapping(self, node: yaml.MappingNode, parts: list[str | int]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        first_line: dict[str, int] = {}
        for key_node, value_node in node.value:
            key_line = key_node.start_mark.line + 1
            if isinstance(key_node, _AliasNode):
                self.alias(parts, key_node)
                continue
            if key_node.tag == _TAG + "merge":
                self.lines[format_key_path([*parts, "<<"])] = key_line
                self.report([*parts, "<<"], "merge keys (<<) are not allowed")
                continue
            if not isinstance(key_node, yaml.ScalarNode):
                self.report(parts, "keys must be plain names", line=key_line)
                continue
            key = str(key_node.value)
            path = [*parts, key]
            if key in out:
                msg = f"duplicate key {key!r} (first on line {first_line[key]})"
                self.report(path, msg, line=key_line)
                continue
            first_line[key] = key_line
            self.lines[format_key_path(path)] = key_line
            out[key] = self.value(value_node, path)
        return out


def _yaml_problem(file: str, exc: yaml.YAMLError, text: str) -> Problem:
    """A YAML syntax error as one problem; the offending text is never quoted."""
    if isinstance(exc, yaml.MarkedYAMLError):
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        what = exc.problem or exc.context or "invalid YAML"
        if exc.context and exc.problem:
            what = f"{exc.problem} ({exc.context})"
        return Problem(file, "(yaml)", line, f"YAML syntax error: {what}")
    position = getattr(exc, "position", None)
    if isinstance(position, int):
        line = text.count("\n", 0, position) + 1
        return Problem(file, "(yaml)", line, "the file contains a character YAML does not allow")
    return Problem(file, "(yaml)", None, "YAML syntax error")


def _compose(loader: _StrictLoader, file: str, text: str) -> yaml.Node | None:
    """The document's root node; nesting and syntax errors as a :class:`MissionError`."""
    try:
        return loader.get_single_node()
    except _DepthError as exc:
        msg = f"nesting deeper than {MAX_DEPTH} levels is not allowed"
        raise MissionError([Problem(file, "(yaml)", exc.line, msg)]) from None
    except RecursionError:
        msg = f"nesting deeper than {MAX_DEPTH} levels is not allowed"
        raise MissionError([Problem(file, "(yaml)", None, msg)]) from None
    except yaml.YAMLError as exc:
        raise MissionError([_yaml_problem(file, exc, text)]) from None


def parse_raw_text(text: str, file: str = "<string>") -> tuple[RawMission, LineMap]:
    """Parse YAML ``text`` into ``(raw dict, key path -> line)``; structural checks only."""
    if len(text.encode("utf-8", errors="surrogatepass")) > MAX_FILE_BYTES:
        raise MissionError([Problem(file, "(file)", None, "file is larger than 1 MiB")])
    lines: LineMap = {}
    report = Reporter(file, lines)
    loader: _StrictLoader | None = None
    try:
        try:
            loader = _StrictLoader(text)
        except yaml.YAMLError as exc:
            raise MissionError([_yaml_problem(file, exc, text)]) from None
        node = _compose(loader, file, text)
        if node is None:
            raise MissionError([Problem(file, "(root)", None, "the mission is empty")])
        lines["(root)"] = node.start_mark.line + 1
        if not isinstance(node, yaml.MappingNode) or isinstance(node, _AliasNode):
            report([], _TOP_LEVEL_MESSAGE)
            raise MissionError(report.sorted())
        converter = _Converter(loader, report)
        raw = converter.value(node, [])
        converter.finish()
    finally:
        if loader is not None:
            loader.dispose()
    if report.problems:
        raise MissionError(report.sorted())
    return (raw if isinstance(raw, dict) else {}), lines


def read_text(path: Path, file: str) -> str:
    """The file's text, at most 1 MiB of UTF-8; raises :class:`MissionError`."""
    try:
        with path.open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise MissionError(
            [Problem(file, "(file)", None, f"cannot read the file: {reason}")]
        ) from None
    if len(data) > MAX_FILE_BYTES:
        raise MissionError([Problem(file, "(file)", None, "file is larger than 1 MiB")])
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise MissionError([Problem(file, "(file)", None, "file is not UTF-8 text")]) from None


def load_raw(path: str | Path) -> tuple[RawMission, LineMap]:
    """Read and parse a mission file without validating it: ``(raw dict, lines)``."""
    return parse_raw_text(read_text(Path(path), str(path)), file=str(path))
