"""The planner process's entry point: ``python -m companion.daemon.plan_child FD``.

:class:`~companion.daemon.plan_process.PlanProcess` starts it with one end of a socket
pair as ``FD``; everything it does is :func:`~companion.daemon.plan_process.child_main`.
A module of its own, so that the child imports ``plan_process`` once, by its name (the
classes it unpickles live there), and never the daemon's main script.
"""

from __future__ import annotations

import sys

from companion.daemon.plan_process import child_main

__all__: list[str] = []

if __name__ == "__main__":
    child_main(int(sys.argv[1]))
