"""The `station` command: parse, call one function, print. No physics here.

    main.py      the command group, the entry point `main`, exit codes
    commands.py  simulate, import, fit, demo
    live.py      record, replay, list, recover
"""
from __future__ import annotations

from . import commands, live  # noqa: F401 - register the commands on the group
from .main import cli, main

__all__ = ["cli", "main"]
