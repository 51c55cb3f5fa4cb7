"""`station compile`: compile the kernels once, ahead of the first fit, into the kernel cache.

The propagation, observation and exact-physics kernels are compiled by numba on first use and kept
in the kernel cache (station._runtime: a directory keyed by the compiled sources). With an empty
cache the first fit of a fresh install pays that compile (about a minute of CPU on this project's
2-core machine); `station compile` pays it ahead, at install (the README's first command runs it),
by running every kernel once: a short exact-physics swing with massive arms (the simulator's
kernels), its fit by the default model with arm dynamics (the complex-step kernels of the extended
family), by the linear model (the tangent-linear kernels) and a linear-physics simulation, every
kernel by the JIT. Then it builds the linear and the default model's fit kernels ahead of time
(station._aot: a fresh process's first fit without numba's initialisation; a one-line warning
where that cannot be built) and writes the station's
Python bytecode (where Python does not write it itself). A second run finds everything cached and
takes a few seconds.
"""
from __future__ import annotations

import time

import click

from .main import cache_directory, cache_is_empty, cli


def _steps():
    """(label, function) of every compile step, in order."""
    from ..estimation import FitOptions, fit
    from ..io.presets import simulate_preset

    held: dict = {}

    def exact():
        held["rig"], held["series"] = simulate_preset("beaver", 8.0, seed=0, physics="exact")

    def default():
        from ..model import get_variant
        from ..model.contract import batch
        name = "linear+nonlinear-kinematics+arm-dynamics"
        fit(held["series"], held["rig"], model=name, options=FitOptions(max_iterations=1))
        # its outputs alone in complex arithmetic: the complex-step kernels, which the diagnosis's
        # timing hypotheses and long records take
        model = get_variant(name)
        model.outputs(batch(model.default_parameters(held["rig"]).values()), held["series"].t, held["rig"])

    def linear():
        fit(held["series"], held["rig"], model="linear", options=FitOptions(max_iterations=1))

    def linear_physics():
        simulate_preset("beaver", 8.0, seed=0, physics="linear")

    return [("exact physics (the simulator)", exact),
            ("the default model (trajectory-tangent sensitivities)", default),
            ("the linear model (tangent-linear sensitivities)", linear),
            ("linear physics (the simulator)", linear_physics)]


def _bytecode() -> float:
    """Write the station's and the drivers' bytecode (__pycache__) beside their sources, where Python
    itself does not (PYTHONDONTWRITEBYTECODE, a source tree imported for the first time): a new
    process then imports the station in ~2 s instead of ~3.5 s on this project's 2-core machine.
    Best effort: a read-only tree keeps its sources only. Returns the seconds it took."""
    import compileall
    from pathlib import Path

    t0 = time.perf_counter()
    root = Path(__file__).resolve().parents[2]
    for d in (root / "station", root / "drivers"):
        if d.is_dir():
            try:
                compileall.compile_dir(str(d), quiet=2)
            except OSError:
                pass
    return time.perf_counter() - t0


@cli.command("compile")
def compile_cmd() -> None:
    """Compile the kernels into the kernel cache now, so that the first fit starts at once.

    Run once after installing (about a minute the first time; a second or two when they are
    already compiled). The cache is keyed by the kernels' sources: after an update the station
    compiles again (here, or on its first fit)."""
    click.echo(f"kernel cache: {cache_directory()}")
    total = time.perf_counter()
    cpu = time.process_time()
    from .. import _aot
    steps = _steps()
    total_steps = len(steps) + 2   # then the ahead-of-time kernels and the bytecode
    for k, (label, step) in enumerate(steps, start=1):
        t0 = time.perf_counter()
        click.echo(f"  [{k}/{total_steps}] {label} ...", nl=False)
        with _aot.jit_only():   # the JIT's kernels, compiled and cached (the twins are built from them)
            step()
        click.echo(f" {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    click.echo(f"  [{len(steps) + 1}/{total_steps}] the fits' kernels ahead of time (a fresh process's "
               "first fit) ...", nl=False)
    try:
        _aot.build()
        click.echo(f" {time.perf_counter() - t0:.1f} s")
    except _aot.BuildError as exc:
        click.echo(" not built")
        click.echo(f"warning: {exc}: a fresh process's first fit loads the JIT kernels instead (numba's "
                   "initialisation, a few tenths of a second)", err=True)
    click.echo(f"  [{total_steps}/{total_steps}] the station's Python bytecode ...", nl=False)
    click.echo(f" {_bytecode():.1f} s")
    took = f"{time.perf_counter() - total:.1f} s ({time.process_time() - cpu:.1f} s of CPU)"
    if cache_is_empty():
        click.echo(f"warning: kernels compiled in {took} but the cache could not keep them (read-only or full "
                   "disk?): every new process compiles them again; set NUMBA_CACHE_DIR to a writable directory",
                   err=True)
        return
    click.echo(f"kernels compiled and cached in {took}")
