"""Models of the suspended body: the contract, the named variants, the derivation and its generated code.

    contract.py   Variant: what a model gives the estimator and the simulator (station.model.contract)
    equations.py  eqs. (4) and (6), each once, with their derivatives
    propagate.py  the integration grid, ETD3 propagation, the Hermite step
    tangent.py    exact tangent-linear sensitivities of the linear family
    linear.py     `linear`: the paper's model, eqs. (3)-(6)
    extended.py   `linear+EXT+...`: the linear model with extensions, the diagnosis's named hypotheses
    hypotheses/   one module per extension (nonlinear-kinematics, arm-dynamics, lateral-friction, ...)
    forcing.py    the extensions' generalized forces and the exact remainder
    exact.py      the exact nonlinear dynamics and outputs (Kane's form of the derived Lagrangian)
    derive.py     sympy derivation (development time) -> generated.py, generated_exact.py

A variant is registered by one line in VARIANTS below; an extension by one import line in
hypotheses/__init__.py. `get_variant(name)` returns an instance of either kind of name.
"""
from __future__ import annotations

from .._runtime import limit_kernel_threads, tolerate_cache_faults
from ..errors import StationError

tolerate_cache_faults()   # before any kernel is compiled: a full disk never fails a fit
limit_kernel_threads()    # numba is loaded now: STATION_KERNEL_THREADS, if set, limits its kernels

from . import hypotheses  # noqa: F401 - registers the extensions
from .contract import Variant
from .extended import EXTENSIONS, ExtendedModel
from .linear import LinearModel

VARIANTS: dict[str, type[Variant]] = {
    LinearModel.name: LinearModel,
}
"""Every registered model variant by name; "linear+EXT+..." combines the linear model with extensions."""


def get_variant(name: str) -> Variant:
    """The model variant `name` (an instance): a registered variant, or "linear+EXT+..." (station.model.extended).
    StationError naming the known ones."""
    if name in VARIANTS:
        return VARIANTS[name]()
    parts = [p.strip() for p in name.split("+")]
    if len(parts) < 2 or parts[0] != "linear":
        hint = f" (an extension: linear+{name})" if name in EXTENSIONS else ""
        raise StationError(f"unknown model variant {name!r}{hint} (expected one of: {', '.join(VARIANTS)}, "
                           f"or linear+EXTENSION+... with extensions {', '.join(EXTENSIONS)})")
    exts = []
    for p in parts[1:]:
        if p not in EXTENSIONS:
            raise StationError(f"unknown model extension {p!r} in {name!r} (expected one of: {', '.join(EXTENSIONS)})")
        if any(e.name == p for e in exts):
            raise StationError(f"model {name!r} names {p} twice")
        exts.append(EXTENSIONS[p]())
    return ExtendedModel(exts)


__all__ = ["EXTENSIONS", "VARIANTS", "Variant", "get_variant"]
