"""The aircraft's inertia for people and programs: the paper's Table 1 layout as text, and the
JSON of `station inertia --json` (pure: strings and dicts out).

JSON contract::

    {"load_conditions": {NAME: {"mass", "cg": {"x", "y", "z"},
                                "inertia": {"Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz"},
                                "corrected": {"mass", "cg": {...}, "inertia": {...}},   # test weights removed
                                "conditioning": {COMPONENT: "determined" | "poorly determined" | "not determined"}}},
     "added_air_removed": {NAME: {"mass", "cg", "inertia"}} or null,    # only with --remove-added-air
     "reproducibility": {NAME: {ATTACHMENT: {PARAM: {"unit", "mean", "scatter",
                                                     "swings": [{"name", "value", "sigma"}]}}}},
     "swings": [{"name", "load_condition", "attachment", "attitude_deg": {"psi", "theta", "phi"},
                 "cg": {"x", "y", "z"}}],
     "singular_values": {NAME: [...]}, "notes": [...]}

Every number is {"value", "sigma", "unit"}, SI; c.g. in F_A from the aircraft datum, inertia about
the aircraft's own c.g. in F_A axes; value and sigma null where not determined; the mass's sigma
is the rig file's stated [uncertainty] mass (null when none is stated). "sigma" in
reproducibility is each swing's Cramer-Rao bound.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from .combine import CG_NAMES, Combined, Quantity, _num
from .setup import LoadCondition

TABLE_ORDER = ("x", "y", "z", "Ixx", "Iyy", "Izz", "Iyz", "Ixy", "Ixz")
"""The paper's Table 1 column order: c.g. x, y, z; Ix, Iy, Iz, Iyz, Ixy, Ixz."""


def _block(c: Combined, mass_sigma: float | None) -> dict:
    return {"mass": {"value": _num(c.mass.value), "sigma": _num(mass_sigma), "unit": "kg"},
            "cg": {k: q.to_json() for k, q in c.cg.items()},
            "inertia": {k: q.to_json() for k, q in c.inertia.items()}}


def to_json(results: Mapping[str, LoadCondition], mass_sigma: Mapping[str, float | None],
            notes: Sequence[str] = ()) -> dict:
    """The `station inertia --json` object (module docstring)."""
    lcs = {}
    for name, lc in results.items():
        d = _block(lc.raw, mass_sigma.get(name))
        d["corrected"] = _block(lc.corrected, mass_sigma.get(name))
        d["conditioning"] = dict(lc.corrected.conditioning)
        lcs[name] = d
    air = {n: _block(lc.air_removed, mass_sigma.get(n)) for n, lc in results.items() if lc.air_removed is not None}
    return {
        "load_conditions": lcs,
        "added_air_removed": air or None,
        "reproducibility": {n: {a: {p: s.to_json() for p, s in ps.items()} for a, ps in lc.reproducibility.items()}
                            for n, lc in results.items()},
        "swings": [{"name": s.name, "load_condition": n, "attachment": s.attachment,
                    "attitude_deg": dict(zip(("psi", "theta", "phi"), s.attitude_deg)),
                    "cg": {k: {"value": v, "sigma": sg, "unit": "m"} for k, v, sg in zip(CG_NAMES, s.cg, s.cg_sigma)}}
                   for n, lc in results.items() for s in lc.corrected.swings],
        "singular_values": {n: list(lc.corrected.singular_values) for n, lc in results.items()},
        "notes": list(notes),
    }


def _cell(q: Quantity, digits: int) -> str:
    if q.value is None:
        return "not det."
    s = f"{q.value:.{digits}f}"
    return s + ("" if q.sigma is None else f" ({q.sigma:.2g})")


def _row(label: str, c: Combined) -> str:
    cells = [_cell(c.cg[k], 4) for k in CG_NAMES] + [_cell(c.inertia[k], 0) for k in TABLE_ORDER[3:]]
    return f"{label:16s}{c.mass.value:9.1f}  " + "".join(f"{x:>20s}" for x in cells)


def table_text(results: Mapping[str, LoadCondition], title: str = "") -> str:
    """The Table 1 layout: per load condition the raw row (test weights on) and, where the load
    condition has test weights, the corrected row; sigma in brackets; then the conditioning."""
    head = (f"{'load condition':16s}{'mass kg':>9s}  " + "".join(f"{h:>20s}" for h in
            ("x m", "y m", "z m", "Ix kg m^2", "Iy kg m^2", "Iz kg m^2", "Iyz kg m^2", "Ixy kg m^2", "Ixz kg m^2")))
    lines = [title or "aircraft c.g. in F_A from the datum [m]; moments and products of inertia about the "
             "aircraft's own c.g., F_A axes [kg m^2]; (1 sigma)", head]
    for name, lc in results.items():
        lines.append(_row(name, lc.raw))
        if lc.test_weights:
            lines.append(_row(f"{name}-corrected", lc.corrected))
        if lc.air_removed is not None:
            lines.append(_row(f"{name}-air removed", lc.air_removed))
    lines.append("")
    for name, lc in results.items():
        cond = lc.corrected.conditioning
        bad = [f"{k} {v}" for k, v in cond.items() if v != "determined"]
        sv = ", ".join(f"{v:.3g}" for v in lc.corrected.singular_values)
        lines.append(f"conditioning {name}: " + ("every component determined" if not bad else "; ".join(bad))
                     + f" (relative singular values of the design: {sv})")
    return "\n".join(lines)


def reproducibility_text(results: Mapping[str, LoadCondition]) -> str:
    """Each swing's estimate with its Cramer-Rao sigma beside the scatter over the swings of one
    configuration (load condition and attachment; the paper's Fig. 6)."""
    lines = ["reproducibility: each swing's estimate (Cramer-Rao sigma), and the scatter over the swings "
             "of one configuration"]
    for name, lc in results.items():
        for att, params in lc.reproducibility.items():
            first = next(iter(params.values()))
            lines.append(f"  load condition {name}, attachment {att}: {len(first.swings)} swing(s)")
            lines.append("    " + f"{'swing':28s}" + "".join(f"{p + ' ' + s.unit:>24s}" for p, s in params.items()))
            for i, sw in enumerate(first.swings):
                cells = []
                for s in params.values():
                    sg = s.sigma_cr[i]
                    cells.append(f"{s.values[i]:.6g}" + ("" if sg is None else f" ({sg:.2g})"))
                lines.append("    " + f"{sw[-28:]:28s}" + "".join(f"{c:>24s}" for c in cells))
            lines.append("    " + f"{'mean':28s}" + "".join(f"{s.mean:>24.6g}" for s in params.values()))
            lines.append("    " + f"{'scatter (std over swings)':28s}" + "".join(
                f"{'-' if s.scatter is None else format(s.scatter, '.2g'):>24s}" for s in params.values()))
            lines.append("    " + f"{'mean Cramer-Rao sigma':28s}" + "".join(
                f"{_mean_sigma(s.sigma_cr):>24s}" for s in params.values()))
    return "\n".join(lines)


def _mean_sigma(sig: Sequence[float | None]) -> str:
    vals = [s for s in sig if s is not None]
    return "-" if not vals else f"{sum(vals) / len(vals):.2g}"
