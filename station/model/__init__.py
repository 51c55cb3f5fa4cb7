"""Models of the suspended body: the contract, the named variants, the derivation and its generated code.

    contract.py   Variant: what a model gives the estimator and the simulator (station.model.contract)
    equations.py  eqs. (4) and (6), each once, with their derivatives
    propagate.py  the integration grid, ETD3 propagation, the Hermite step
    tangent.py    exact tangent-linear sensitivities of the linear family
    linear.py     `linear`: the paper's model, eqs. (3)-(6)
    viscous.py    `viscous-damping`: linear damping beside the quadratic law (4)
    derive.py     sympy derivation (development time) -> generated.py

A variant is registered by one line in VARIANTS below; `get_variant(name)` returns an instance.
"""
from __future__ import annotations

from ..errors import StationError
from .contract import Variant
from .linear import LinearModel
from .viscous import ViscousDamping

VARIANTS: dict[str, type[Variant]] = {
    LinearModel.name: LinearModel,
    ViscousDamping.name: ViscousDamping,
}
"""Every registered model variant by name."""


def get_variant(name: str) -> Variant:
    """The model variant registered under `name` (an instance); StationError naming the known ones."""
    try:
        return VARIANTS[name]()
    except KeyError:
        raise StationError(f"unknown model variant {name!r} (expected one of: {', '.join(VARIANTS)})") from None


__all__ = ["VARIANTS", "Variant", "get_variant"]
