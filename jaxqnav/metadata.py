"""Self-describing results: what every netCDF file jaxqnav writes says about itself.

:func:`describe` gives every data variable and coordinate a ``long_name`` and ``units`` (where
it has none), and the Dataset CF-style global attributes: ``Conventions``, ``history`` (a line
per writing: UTC time, the command line, the jaxqnav version and git revision), ``source`` and
the versions of jaxqnav, jax, jaxlib and numpy, and ``git_revision`` when jaxqnav runs from a
git checkout (``+dirty`` with uncommitted changes). :func:`jaxqnav.results.save_netcdf` calls
it, so sweep, heatmap and seed-study files all carry it. Units follow the quantity: ``1`` for
probabilities, rates, indices and other dimensionless numbers, ``steps`` for lengths and
horizons, ``episodes`` for budgets, ``reward`` for returns and Q-values, ``count`` for counts.
"""

from __future__ import annotations

import datetime
import functools
import os
import subprocess
import sys

__all__ = ["describe", "provenance", "git_revision", "UNITS", "CONVENTIONS"]

CONVENTIONS = "CF-1.10"

# name -> (long_name, units) for the variables and coordinates jaxqnav writes
UNITS = {
    "success": ("reached the goal", "1"),
    "return": ("undiscounted episode return", "reward"),
    "length": ("episode length", "steps"),
    "collisions": ("collisions in the episode", "count"),
    "q": ("final Q-table", "reward"),
    "q_mean": ("running mean of the per-episode Q-tables", "reward"),
    "greedy_success": ("P(greedy policy of the last Q-table reaches the goal within max_steps)", "1"),
    "greedy_success_mean": ("P(greedy policy of the averaged Q-table reaches the goal within max_steps)", "1"),
    "success_low": ("lower end of the success probability's 95 % interval", "1"),
    "success_high": ("upper end of the success probability's 95 % interval", "1"),
    "success_mc": ("Monte Carlo estimate of the success probability", "1"),
    "learned_by_seed": ("success probability of each learned agent", "1"),
    "obstacle_map": ("static walls (True: blocked)", "1"),
    "alpha": ("learning rate alpha", "1"),
    "gamma": ("discount factor gamma", "1"),
    "epsilon": ("epsilon-greedy exploration probability", "1"),
    "temperature": ("Boltzmann temperature tau", "reward"),
    "lam": ("eligibility-trace decay lambda", "1"),
    "max_steps": ("horizon T (steps per episode at most)", "steps"),
    "num_episodes": ("training episodes", "episodes"),
    "seed": ("seed index (the run's key is fold_in(root_key, seed))", "1"),
    "episode": ("episode index", "1"),
    "state": ("state index", "1"),
    "action": ("action", "1"),
    "row": ("grid row", "1"),
    "col": ("grid column", "1"),
    "policy": ("policy", "1"),
}


@functools.lru_cache(maxsize=1)
def git_revision() -> str:
    """The git commit of the checkout jaxqnav runs from (``+dirty`` with uncommitted changes),
    or ``""`` for an installed copy."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.exists(os.path.join(root, ".git")):
        return ""
    try:
        rev = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return f"{rev}+dirty" if rev and dirty else rev


def provenance(command: str | None = None) -> dict[str, str]:
    """The global attributes of a file written now: ``history`` (one line), ``source`` and the
    versions (see the module docstring)."""
    import jax
    import jaxlib
    import numpy as np

    from . import __version__

    rev = git_revision()
    command = command if command is not None else " ".join([os.path.basename(sys.argv[0])] + sys.argv[1:])
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {
        "history": f"{when}: {command} (jaxqnav {__version__}{', git ' + rev if rev else ''})",
        "source": f"jaxqnav {__version__}",
        "jaxqnav_version": __version__, "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__, "numpy_version": np.__version__,
        **({"git_revision": rev} if rev else {}),
    }


def _fallback(name: str) -> tuple[str, str]:
    if name.startswith("reward"):
        return f"env param {name}", "reward"
    return name.replace("_", " "), "1"


def describe(ds, command: str | None = None):
    """``ds`` (a copy) with ``long_name``/``units`` on every variable and coordinate and the
    global attributes of :func:`provenance` (``history`` appended to any earlier lines)."""
    ds = ds.copy()
    for name in list(ds.data_vars) + list(ds.coords):
        long_name, units = UNITS.get(name, _fallback(str(name)))
        attrs = ds[name].attrs  # the variable's own attrs (coordinates too)
        attrs.setdefault("long_name", long_name)
        attrs.setdefault("units", units)
    info = provenance(command)
    earlier = str(ds.attrs.get("history", "")).strip()
    ds.attrs.update(info)
    ds.attrs["history"] = (earlier + "\n" if earlier else "") + info["history"]
    ds.attrs["Conventions"] = CONVENTIONS
    return ds
