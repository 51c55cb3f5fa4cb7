"""The `station` command: parse, call one function, print. No physics here.

    main.py      the command group, the entry point `main`, exit codes
    commands.py  simulate, import, fit, demo
    live.py      record, replay, list, recover
    inertia.py   inertia (the aircraft's c.g. and tensor), fit --joint
    report_cmd.py  report (the campaign's self-contained HTML page)
    compile_cmd.py compile (the kernels into the kernel cache, ahead of the first fit)
"""
from __future__ import annotations

from . import commands, compile_cmd, inertia, live, report_cmd  # noqa: F401 - register the commands on the group
from .main import cli, main

__all__ = ["cli", "main"]
