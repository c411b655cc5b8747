"""The batch-twin rule (CONTRIBUTING.md "Batch twins"): every batch form is listed with its
scalar form, both exist, and a unit test exercises the pair.

The lockstep campaign engine flies many runs at once through batch twins; the daemon and
the offline simulator use the scalar forms. A change to one is a change to both, so a new
``*_batch`` function, ``*Batch`` class or ``command_batch`` method must be added here.
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest
from helpers.paths import ROOT

# (scalar form, batch twin) as "module:qualified.name"
TWINS = [
    ("guidance.limits:apply_limits", "guidance.limits:apply_limits_batch"),
    ("guidance.limits:FlightState", "guidance.limits:FlightBatch"),
    ("guidance.intercept:step_approach", "guidance.intercept:step_approach_batch"),
    ("guidance.parallel:table1_velocity", "guidance.parallel:table1_velocity_batch"),
    ("guidance.law:GuidanceLaw.command", "guidance.law:GuidanceLaw.command_batch"),
    ("guidance.parallel:ParallelNavigation.command",
     "guidance.parallel:ParallelNavigation.command_batch"),
    ("guidance.baselines:PPN.command", "guidance.baselines:PPN.command_batch"),
    ("guidance.baselines:APN.command", "guidance.baselines:APN.command_batch"),
    ("guidance.baselines:PurePursuit.command", "guidance.baselines:PurePursuit.command_batch"),
    ("sitl_harness.models.vehicle:advance", "sitl_harness.models.vehicle:advance_batch"),
    ("estimation.tracker:TargetTracker", "estimation.batch_tracker:BatchIMMTracker"),
    ("estimation.target_estimate:PerfectMeasurementEstimator",
     "estimation.target_estimate:PerfectMeasurementBatch"),
    ("companion.navigation.scoring:EngagementScore",
     "companion.navigation.scoring:EngagementScoreBatch"),
    ("companion.campaign.outcome:fly", "companion.campaign.lockstep:fly_batch"),
    ("obstacles.avoidance:_rank_key", "obstacles.avoidance:rank_batch"),
]
PACKAGES = ("companion", "guidance", "estimation", "obstacles", "sitl_harness")


def _resolve(ref: str) -> object:
    module, qualname = ref.split(":")
    obj: object = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _short(ref: str) -> str:
    return ref.split(":")[1].split(".")[-1]


def _owner(ref: str) -> str:
    """The class of a method twin (what a test names), else the function or class."""
    parts = ref.split(":")[1].split(".")
    return parts[0]


@pytest.mark.parametrize(("scalar", "batch"), TWINS, ids=[_short(b) for _, b in TWINS])
def test_both_forms_exist(scalar, batch):
    assert callable(_resolve(scalar))
    assert callable(_resolve(batch))


def _unit_test_texts() -> dict[Path, str]:
    return {p: p.read_text() for p in (ROOT / "tests" / "unit").rglob("test_*.py")}


@pytest.mark.parametrize(("scalar", "batch"), TWINS, ids=[_short(b) for _, b in TWINS])
def test_a_unit_test_checks_the_pair(scalar, batch):
    names_batch = {_short(batch), _owner(batch)}
    names_scalar = {_short(scalar), _owner(scalar)}
    hits = [p for p, text in _unit_test_texts().items()
            if any(n in text for n in names_batch) and any(n in text for n in names_scalar)]
    assert hits, f"no unit test names both {scalar} and {batch}"


def _batch_definitions() -> set[str]:
    """Every public batch form in the library, as "module:qualified.name"."""
    found = set()
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            tree = ast.parse(path.read_text())
            for node in tree.body:
                if isinstance(node, ast.FunctionDef | ast.ClassDef) and _is_batch(node.name):
                    found.add(f"{module}:{node.name}")
                if isinstance(node, ast.ClassDef):
                    for item in node.body:
                        if isinstance(item, ast.FunctionDef) and _is_batch(item.name):
                            found.add(f"{module}:{node.name}.{item.name}")
    return found


def _is_batch(name: str) -> bool:
    return not name.startswith("_") and (name.endswith("_batch") or name.endswith("Batch"))


def test_every_batch_form_is_listed():
    listed = {b for _, b in TWINS}
    unlisted = sorted(_batch_definitions() - listed)
    assert not unlisted, f"batch forms without a listed scalar twin: {unlisted}"


def test_the_rule_finds_an_unlisted_twin(tmp_path):
    tree = ast.parse("def speed_batch(x):\n    return x\nclass GridBatch:\n    pass\n")
    names = {n.name for n in tree.body if _is_batch(n.name)}
    assert names == {"speed_batch", "GridBatch"}
