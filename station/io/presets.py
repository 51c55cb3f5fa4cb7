"""The built-in presets: station/presets/<name>.toml (a rig file) and <name>-truth.toml (its simulation truth)."""
from __future__ import annotations

from pathlib import Path

from typing import TYPE_CHECKING

from ..errors import RigFileError, StationError
from ..rig import Rig
from .rigfile import load_rig

if TYPE_CHECKING:  # the simulator is imported when a truth is asked for, not with the rig files
    from ..series import ImuSeries
    from ..simulation import Truth

PRESET_DIR = Path(__file__).resolve().parents[1] / "presets"


def presets() -> tuple[str, ...]:
    """Names of the built-in rig files (the presets' simulation truths, *-truth.toml, are not rigs)."""
    return tuple(sorted(p.stem for p in PRESET_DIR.glob("*.toml") if not p.stem.endswith("-truth")))


def preset_path(name: str) -> Path:
    """Path of a built-in rig file; RigFileError listing the presets if there is none by that name."""
    path = PRESET_DIR / f"{name}.toml"
    if not path.is_file() or "/" in name or "\\" in name:
        raise RigFileError(f"unknown preset \"{name}\" (expected one of: {', '.join(presets())})")
    return path


def load_preset(name: str) -> Rig:
    """The Rig of a built-in rig file (e.g. "beaver")."""
    return load_rig(preset_path(name))


def preset_truth(name: str = "beaver") -> "Truth":
    """The truth of a built-in preset (station/presets/<name>-truth.toml)."""
    from .truthfile import load_truth
    path = PRESET_DIR / f"{name}-truth.toml"
    if not path.exists():
        names = sorted(p.name.removesuffix("-truth.toml") for p in PRESET_DIR.glob("*-truth.toml"))
        raise StationError(f"unknown preset {name!r} (expected one of: {', '.join(names)})")
    return load_truth(path)


def model_physics(model: str) -> str:
    """The physics a model describes, to simulate its swings in: "exact" for a model with
    nonlinear-kinematics (the default one), else "linear" (a model fitted to another's physics
    leaves a coherent misfit: biased values and slow, creeping convergence on long records)."""
    return "exact" if "nonlinear-kinematics" in model.split("+") else "linear"


def simulate_preset(name: str = "beaver", seconds: float = 30.0, seed: int = 0,
                    physics: str = "exact") -> tuple[Rig, "ImuSeries"]:
    """The built-in preset's rig and a simulated swing of `seconds` [s] with noise seed `seed`.

    physics : "exact" (the rig's nonlinear equations, the rig file's arms swinging) or "linear"
    """
    from ..simulation import simulate
    from ..simulation.exact import simulate_exact
    rig = load_preset(name)
    truth = preset_truth(name)
    if physics == "linear":
        return rig, simulate(rig, truth, seed=seed, seconds=seconds)
    effects = {"arm-dynamics": None} if rig.arm_mass else {}
    return rig, simulate_exact(rig, truth, effects, seed=seed, seconds=seconds)
