"""A simulated test campaign written as recordings: a known aircraft hung at several attitudes.

`station demo --aircraft` writes it (no hardware): the Beaver of the DHC-2 flight-dynamics model
(Ix 5368, Iy 6929, Iz 11159, Ixz 118 kg m^2; the paper's Table 1 c.g.) with the suspension beam and
lower links hanging with it and a 50 kg test weight on the left wing (load condition B), at pitch
-5, 0, +5 deg and yaw 45, 90 deg, each swing simulated with the rig's exact physics (the preset's
15 kg arms swinging). Each recording's rig file carries the [aircraft] tables (docs/rig-file.md),
so `station inertia DIR/*.mcap` and `station report DIR/*.mcap` take the files as they are.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from ..aircraft import conversion as cv
from ..aircraft import scenario as sc
from ..errors import StationError
from ..rig import Rig
from ..simulation.exact import simulate_exact
from ..simulation.simulate import Truth
from .aircraftfile import dump_aircraft
from .presets import load_preset, preset_truth
from .recording import RecordingWriter
from .rigfile import dump_rig, parse_rig

DEMO_AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
"""mass [kg], c.g. in F_A [m], Ixx, Iyy, Izz, Ixy, Ixz, Iyz about it [kg m^2]"""
DEMO_PARTS = (cv.MassItem("suspension beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0.0, 0.0, 0.0)),
              cv.MassItem("lower links", 14.0, (0.5, 0.0, -1.25)))
DEMO_WEIGHT = (cv.MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),)
DEMO_ATTITUDES = ((-5.0, 0.0), (0.0, 0.0), (5.0, 0.0), (0.0, 45.0), (0.0, 90.0))
"""(pitch, yaw) [deg]: the paper's three pitch attitudes and two yaw attitudes (its suggestion 3)"""
IMU_IN_A = (1.5, 0.25, -0.5)
"""[m] the IMU in F_A (aligned with F_A)"""


def write_campaign(directory: Path, *, seconds: float = 20.0, seed: int = 0,
                   attitudes: Sequence[tuple[float, float]] = DEMO_ATTITUDES, load_condition: str = "B",
                   progress: Callable[[str], None] | None = None) -> list[Path]:
    """Simulate one swing of `seconds` [s] per attitude into `directory` (created; its files are
    created exclusively, never replaced); the recordings' paths in order."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise StationError(f"{directory}: cannot create the directory ({e.strerror or e})") from None
    base, beaver = load_preset("beaver"), preset_truth("beaver")
    setup, hungs = sc.campaign(DEMO_AIRCRAFT, list(attitudes), DEMO_PARTS, DEMO_WEIGHT, load_condition=load_condition)
    paths = []
    for i, h in enumerate(hungs):
        rig, series = simulate_hung(base, beaver, setup, h, IMU_IN_A, seconds=seconds, seed=seed + i)
        path = directory / f"{load_condition}-{sc.attachment_name(h.pitch_deg, h.yaw_deg)}.mcap"
        with RecordingWriter(path, rig, {"driver": "simulation", "source": "station demo --aircraft",
                                         "seed": str(seed + i), "physics": "exact", "load_condition": load_condition,
                                         "pitch_attitude_deg": repr(h.pitch_deg),
                                         "yaw_attitude_deg": repr(h.yaw_deg)}) as w:
            w.write_series(series)
        if progress is not None:
            progress(f"swing {i + 1}/{len(hungs)}: pitch {h.pitch_deg:+g} deg, yaw {h.yaw_deg:g} deg -> {path}")
        paths.append(path)
    return paths


def simulate_hung(base: Rig, truth: Truth, setup, hung: sc.Hung, imu_in_a: tuple[float, float, float], *,
                  seconds: float, seed: int, position_error: tuple[float, float] = (0.0, 0.0)):
    """One attitude's rig file (base's, with the attitude's mass and IMU installation and the
    campaign's [aircraft] tables `setup`) and its swing of `seconds` [s] simulated with the rig's
    exact physics (the preset's arms): (Rig, ImuSeries). truth : the base swing's values (damping,
    initial state, ...), its body values replaced by the hung attitude's."""
    rig, imu = sc.rig_for(base, hung, imu_in_a, position_error=position_error)
    rig = parse_rig(dump_rig(rig) + "\n" + dump_aircraft(setup), "campaign-rig.toml")
    values = dict(truth.values)
    values.update({k: hung.swing[k] for k in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "Ix_B", "Ixy_B", "Ixz_B")})
    values.update(imu)
    return rig, simulate_exact(rig, Truth(values, seconds=seconds, seed=seed), {"arm-dynamics": None})


def demo_truth() -> dict[str, float]:
    """The demo aircraft's own c.g. [m] and tensor [kg m^2] (test weight and rig parts removed)."""
    from ..aircraft.tensors import COMPONENTS
    out = dict(zip(("x", "y", "z"), DEMO_AIRCRAFT.cg))
    out.update(zip(COMPONENTS, DEMO_AIRCRAFT.inertia))
    return out
