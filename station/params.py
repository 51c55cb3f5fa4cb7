"""Named model parameters: name, value, unit, status, bounds, description (lmfit/astropy style).

Status is one of
    free      estimated
    fixed     held at its value (with a reason: e.g. measured separately)
    excluded  not part of the model for this fit (with a reason: e.g. not identifiable)
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Iterable, Iterator

FREE, FIXED, EXCLUDED = "free", "fixed", "excluded"
STATUSES = (FREE, FIXED, EXCLUDED)


@dataclass(frozen=True)
class Parameter:
    """One named parameter, SI units (angles in rad inside; the CLI shows degrees)."""

    name: str
    value: float
    unit: str
    status: str = FREE
    reason: str = ""
    bounds: tuple[float, float] = (-float("inf"), float("inf"))
    description: str = ""

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"parameter {self.name}: status must be one of {STATUSES}, found {self.status!r}")


class ParameterSet:
    """An ordered, immutable collection of Parameters addressed by name."""

    def __init__(self, params: Iterable[Parameter]):
        self._p: dict[str, Parameter] = {}
        for p in params:
            if p.name in self._p:
                raise ValueError(f"duplicate parameter {p.name}")
            self._p[p.name] = p

    def __getitem__(self, name: str) -> Parameter:
        return self._p[name]

    def __contains__(self, name: object) -> bool:
        return name in self._p

    def __iter__(self) -> Iterator[Parameter]:
        return iter(self._p.values())

    def __len__(self) -> int:
        return len(self._p)

    def names(self) -> list[str]:
        return list(self._p)

    def free_names(self) -> list[str]:
        """Names of the free parameters, in the set's stable order."""
        return [p.name for p in self._p.values() if p.status == FREE]

    def values(self) -> dict[str, float]:
        """Every parameter's value by name (free, fixed and excluded)."""
        return {n: p.value for n, p in self._p.items()}

    def with_values(self, values: dict[str, float]) -> "ParameterSet":
        """A copy with some values replaced (the constructor called directly: dataclasses.replace
        took a third of a joint fit's bookkeeping)."""
        return ParameterSet(Parameter(p.name, float(values[p.name]), p.unit, p.status, p.reason, p.bounds,
                                      p.description) if p.name in values else p
                            for p in self._p.values())

    def with_status(self, name: str, status: str, reason: str = "") -> "ParameterSet":
        """A copy with one parameter's status changed."""
        if name not in self._p:
            raise KeyError(name)
        return ParameterSet(replace(p, status=status, reason=reason) if p.name == name else p
                            for p in self._p.values())

    def __repr__(self) -> str:
        rows = [f"  {p.name:10s} {p.value: .6g} {p.unit:8s} {p.status}" for p in self]
        return "ParameterSet(\n" + "\n".join(rows) + "\n)"
