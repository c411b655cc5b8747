"""``json_text``: every ``--json`` output is strict JSON (docs/spec/cli.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from companion.cli.common import json_text


def _strict_loads(text: str) -> object:
    def refuse(token: str) -> object:
        raise AssertionError(f"non-JSON constant {token} in {text}")

    return json.loads(text, parse_constant=refuse)


def test_non_finite_floats_become_null_recursively() -> None:
    obj = {"a": float("nan"), "b": [float("inf"), (-float("inf"), 1.5)],
           "c": {"d": np.float64("nan"), "e": np.array([1.0, np.inf])}, "f": np.int64(3),
           "g": True, "h": None, "i": "x"}
    assert _strict_loads(json_text(obj)) == {
        "a": None, "b": [None, [None, 1.5]], "c": {"d": None, "e": [1.0, None]}, "f": 3,
        "g": True, "h": None, "i": "x"}


def test_keyword_arguments_reach_json_dumps() -> None:
    assert json_text({"b": 1, "a": 2}, sort_keys=True) == '{"a": 2, "b": 1}'


def test_unencodable_objects_are_still_refused() -> None:
    with pytest.raises(TypeError):
        json_text({"x": object()})
