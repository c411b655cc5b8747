"""Where the tests find the repository's files (one place, whatever a test's depth)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "config" / "missions"
MAPS = ROOT / "config" / "maps"
SCHEMAS = ROOT / "docs" / "spec" / "schemas"  # the --json contracts (docs/spec/cli.md)
EXAMPLES = ROOT / "examples"
