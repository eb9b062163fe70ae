"""Learned policies out of a sweep: greedy policies of its Q-tables and files to take them
elsewhere.

A sweep run with ``keep_q=True`` (``jaxqnav sweep --keep-q``) keeps each agent's final table
``q`` and its averaged table ``q_mean`` (seed 003's test table), dims ``(*grid, seed, state,
action)``. :func:`greedy_policy` reads them; :func:`export_policies` writes the tables and
policies of selected cells as ``.npz`` or ``.json`` (``jaxqnav export``).

Greedy ties: the test phase (:mod:`jaxqnav.greedy_success`) breaks ties uniformly at random,
so ``probabilities`` is uniform over each state's highest-valued actions; ``action`` is the
first of them (a deterministic policy; the same as ``probabilities`` wherever a state has no
tie). A rollout that samples from ``probabilities`` reproduces the test phase's success (tested
through :func:`jaxqnav.gym.to_gymnasium`).
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

import numpy as np

__all__ = ["greedy_policy", "export_policies", "load_policies", "TABLES", "FORMATS"]

TABLES = ("mean", "final")
FORMATS = ("npz", "json")
_VARIABLE = {"mean": "q_mean", "final": "q"}


def _tables(ds, table: str):
    if table not in TABLES:
        raise ValueError(f"table: {table!r} is not one of {TABLES} (mean: the averaged table, final: the last)")
    name = _VARIABLE[table]
    if name not in getattr(ds, "data_vars", {}):
        raise ValueError(f"ds: the sweep kept no Q-tables ({name!r} is missing); run it with keep_q=True "
                         "(jaxqnav sweep --keep-q)")
    return ds[name]


def greedy_policy(ds, table: str = "mean"):
    """The greedy policies of a sweep's tables.

    Args:
      ds: a sweep Dataset with Q-tables (``jq.sweep(..., keep_q=True)``, ``jq.load`` of a
        ``--keep-q`` sweep), or a selection of it.
      table: ``"mean"`` (the averaged table, the test phase's ``greedy_success_mean``) or
        ``"final"`` (the last table, ``greedy_success``).

    Returns:
      an ``xarray.Dataset`` with ``action`` (int32, dims ``(..., seed, state)``: the first
      greedy action) and ``probabilities`` (float32, ``(..., seed, state, action)``: uniform over
      the greedy ties), with the sweep's coordinates.

    Raises:
      ValueError: no tables kept, or an unknown ``table``.
    """
    import xarray as xr

    q = _tables(ds, table)
    values = np.asarray(q.values, np.float32)
    ties = values == values.max(axis=-1, keepdims=True)
    probabilities = (ties / ties.sum(axis=-1, keepdims=True)).astype(np.float32)
    first = np.argmax(ties, axis=-1).astype(np.int32)
    dims = q.dims
    out = xr.Dataset(
        {"policy": (dims[:-1], first, {"long_name": "greedy action (the first of tied actions)",
                                        "units": "1"}),
         "probabilities": (dims, probabilities, {"long_name": "greedy policy, uniform over tied actions",
                                                  "units": "1"})},
        coords=q.coords)
    out.attrs.update({"table": table, "source_variable": _VARIABLE[table]})
    return out


def export_policies(ds, path: str, *, selection: Mapping[str, Any] | None = None, fmt: str | None = None) -> str:
    """Write the tables and greedy policies of the selected cells of ``ds`` to ``path``.

    Args:
      ds: a sweep Dataset with Q-tables.
      path: the file to write (``.npz`` or ``.json``); written atomically.
      selection: ``{dim: value}`` cells (:func:`jaxqnav.selection.select`); None: every cell.
      fmt: ``"npz"`` or ``"json"`` (default: from the extension of ``path``).

    The file holds ``q``, ``q_mean``, ``policy`` and ``policy_probabilities`` of both tables
    (``policy_final``, ``policy_mean``, ...), the dims of each array, the coordinates, the action
    names and the sweep's ``env``, ``env_spec``, ``env_params`` and ``hparams`` attributes, so
    :func:`load_policies` and ``jq.make_from`` can rebuild the world.

    Returns:
      ``path``.

    Raises:
      ValueError: no tables, a bad selection or format.
    """
    from .files import write_atomic
    from .selection import select

    if fmt is None:
        fmt = os.path.splitext(path)[1].lstrip(".").lower()
    if fmt not in FORMATS:
        raise ValueError(f"--format: {fmt!r} is not one of {FORMATS}")
    for name in _VARIABLE.values():
        if name not in ds.data_vars:
            raise ValueError(f"ds: the sweep kept no Q-tables ({name!r} is missing); run it with keep_q=True "
                             "(jaxqnav sweep --keep-q)")
    if selection:
        ds = select(ds, selection)
    arrays: dict[str, tuple[tuple[str, ...], np.ndarray]] = {}
    for table, name in _VARIABLE.items():
        arrays[name] = (ds[name].dims, np.asarray(ds[name].values, np.float32))
        pol = greedy_policy(ds, table)
        arrays[f"policy_{table}"] = (pol["policy"].dims, pol["policy"].values)
        arrays[f"policy_probabilities_{table}"] = (pol["probabilities"].dims, pol["probabilities"].values)
    dims = list(dict.fromkeys(d for dd, _ in arrays.values() for d in dd))
    coords = {d: np.asarray(ds[d].values).tolist() for d in dims if d in ds.coords}
    meta = {"format": "jaxqnav policies 1", "dims": {k: list(v[0]) for k, v in arrays.items()}, "coords": coords,
            "selection": {k: str(v) for k, v in (selection or {}).items()},
            **{k: str(ds.attrs[k]) for k in ("env", "env_class", "env_spec", "env_params", "hparams")
               if k in ds.attrs}}

    def write(tmp):
        with open(tmp, "wb") as f:
            if fmt == "npz":
                np.savez_compressed(f, meta=np.array(json.dumps(meta)), **{k: v for k, (_, v) in arrays.items()})
            else:
                f.write(json.dumps({**meta, "arrays": {k: v.tolist() for k, (_, v) in arrays.items()}}).encode())

    write_atomic(path, write)
    return path


def load_policies(path: str) -> dict[str, Any]:
    """Read a file of :func:`export_policies`: ``{"meta": {...}, name: array, ...}``."""
    if path.endswith(".npz"):
        with np.load(path) as z:
            out = {k: z[k] for k in z.files if k != "meta"}
            meta = json.loads(str(z["meta"]))
    else:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        meta = {k: v for k, v in data.items() if k != "arrays"}
        out = {k: np.asarray(v) for k, v in data["arrays"].items()}
    out["meta"] = meta
    return out
