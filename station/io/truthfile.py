"""Truth files of simulations: TOML with [parameters] NAME = value (SI, rad) and [simulation] settings."""
from __future__ import annotations

import tomllib
from pathlib import Path

from ..errors import StationError
from ..simulation import Truth


def load_truth(path: str | Path) -> Truth:
    """Read a truth TOML file: [parameters] NAME = value (SI, rad), [simulation] seconds, rate, seed,
    noise_scale, model."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StationError(f"{path}: truth file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise StationError(f"{path}: not valid TOML: {exc}") from None
    unknown = set(data) - {"parameters", "simulation"}
    if unknown:
        raise StationError(f"{path}: unknown table(s) {sorted(unknown)} (expected [parameters], [simulation])")
    sim = data.get("simulation", {})
    allowed = {"seconds", "rate", "seed", "noise_scale", "model"}
    if set(sim) - allowed:
        raise StationError(f"{path}: unknown key(s) in [simulation]: {sorted(set(sim) - allowed)}")
    values = {}
    for k, v in data.get("parameters", {}).items():
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise StationError(f"{path}: [parameters] {k} must be a number, found {v!r}")
        values[k] = float(v)
    return Truth(values, **sim)
