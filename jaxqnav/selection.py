"""Picking cells of a sweep by their coordinates: ``alpha=0.1,epsilon=0.1`` on the CLI,
``{"alpha": 0.1}`` in Python.

:func:`parse_selection` reads the CLI text; :func:`select` checks every name against the
Dataset's dimensions and every value against that dimension's coordinates (floats compared to
float32 precision, as the sweep stores them) before it picks, so a typo is an error naming the
field and the values it may take, never an empty result.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["parse_assignments", "parse_selection", "select"]


def parse_assignments(items, flag: str, context: str | None = None) -> dict[str, str]:
    """``["NAME=VALUE", ...]`` -> ``{name: value}`` (text), for a flag such as ``--select`` or
    ``--spec``.

    Raises:
      ValueError: an item without ``=``, an empty name or value, or a name given twice (the
        message names ``flag`` and, where given, the whole ``context`` text).
    """
    where = f" in {context!r}" if context is not None else ""
    out: dict[str, str] = {}
    for item in items:
        name, eq, value = str(item).partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise ValueError(f"{flag}: expected NAME=VALUE, got {str(item).strip()!r}{where}")
        if name in out:
            raise ValueError(f"{flag}: {name!r} is given twice{where}")
        out[name] = value
    return out


def parse_selection(text: str) -> dict[str, str]:
    """``"alpha=0.1,epsilon=0.1"`` -> ``{"alpha": "0.1", "epsilon": "0.1"}`` (values still text;
    :func:`select` reads them by the dimension's type).

    Raises:
      ValueError: see :func:`parse_assignments`.
    """
    return parse_assignments(str(text).split(","), "--select", str(text))


def _match(coord: np.ndarray, value) -> int | None:
    """The index of ``value`` among ``coord``'s values (text read by ``coord``'s dtype), or None."""
    if np.issubdtype(coord.dtype, np.number) or coord.dtype == bool:
        try:
            v = float(value) if not isinstance(value, bool) else float(value)
        except (TypeError, ValueError):
            return None
        hits = np.flatnonzero(np.isclose(coord.astype(np.float64), v, rtol=1e-6, atol=0.0) | (coord == v))
    else:
        hits = np.flatnonzero(coord.astype(str) == str(value))
    return int(hits[0]) if hits.size else None


def select(ds, selection: Mapping[str, Any], *, keep: tuple[str, ...] = ("seed", "state", "action", "episode")):
    """``ds`` at the cells of ``selection`` (``{dim: value}``), each named dimension dropped.

    Args:
      ds: a sweep Dataset (or DataArray).
      selection: dimension name -> value (a number, or text as :func:`parse_selection` gives).
      keep: dimensions that cannot be selected (the per-agent and per-table axes).

    Raises:
      ValueError: a name that is not a selectable dimension (listing them) or a value that is not
        among its coordinates (listing them).
    """
    dims = [d for d in ds.dims if d not in keep]
    picks = {}
    for name, value in selection.items():
        if name not in dims:
            raise ValueError(f"--select: {name!r} is not a dimension of the sweep (its dimensions: "
                             f"{', '.join(dims) if dims else 'none'})")
        coord = np.asarray(ds[name].values)
        index = _match(coord, value)
        if index is None:
            shown = ", ".join(f"{c:g}" if isinstance(c, float) else str(c) for c in coord.tolist())
            raise ValueError(f"--select: {name}={value} is not among its values ({shown})")
        picks[name] = index
    return ds.isel(picks)
