"""The exact references a sweep's learning curves stand beside, per configuration.

For a configuration of a world with an exact model (:func:`jaxqnav.planning.has_exact_model`)
and constant epsilon-greedy exploration:

* epsilon-greedy on Q* (:func:`jaxqnav.planning.epsilon_greedy_on_q_star`): the success and
  length per episode that epsilon-greedy Q-learning converges to;
* the best epsilon-greedy success (:func:`jaxqnav.planning.best_epsilon_greedy_success`): a
  bound on the training success of every epsilon-greedy learner, whatever its rule, step size
  or table; None with track memory, where the learner is not an epsilon-greedy policy over the
  env's state and the bound is none (:func:`jaxqnav.planning.epsilon_greedy_bound_holds`).

:class:`ReferenceCache` computes them on demand and keeps them (and a printed report) in a
sweep folder's ``optima.json`` under the sweep's config digest, so a finished sweep is
reported again without solving anything. The CLI, the plots and notebooks call these.
"""

from __future__ import annotations

import json
import os
from typing import NamedTuple

__all__ = ["ExactReferences", "exact_references", "ReferenceCache", "figure_references", "CACHE_FILE",
           "CACHE_VERSION", "bound_holds"]

CACHE_FILE = "optima.json"
# Version of the cache: a cache of another version (e.g. one whose report
# printed a bound for track memory) is ignored and computed again.
CACHE_VERSION = 2


class ExactReferences(NamedTuple):
    """The references of one configuration.

    Attributes:
      limit: ``(success, length)`` per episode of epsilon-greedy on Q*.
      bound: the best epsilon-greedy success, or None where it bounds nothing
        (track memory).
    """

    limit: tuple
    bound: float | None


def _plain(config: dict) -> dict:
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in config.items()}


def bound_holds(config: dict, base=None) -> bool:
    """Whether the best epsilon-greedy success bounds this configuration's
    learner (not with track memory: :func:`jaxqnav.planning.epsilon_greedy_bound_holds`).

    Args:
      config: the configuration's swept values (names -> values).
      base: the HParams of the fields not in ``config`` (default ``HParams()``).
    """
    from .hparams import HParams
    from .planning import epsilon_greedy_bound_holds

    base = HParams() if base is None else base
    return epsilon_greedy_bound_holds(config.get("track_memory", base.track_memory))


def exact_references(env, params, config: dict, base=None) -> ExactReferences | None:
    """The references of one configuration, or None (no exact model, Boltzmann
    exploration or an epsilon schedule).

    Args:
      env, params: the sweep's world and base params.
      config: the configuration's swept values: HParams fields and scalar env
        params (names -> values).
      base: the HParams of the fields not in ``config`` (default ``HParams()``).
    """
    from .hparams import HParams
    from .planning import best_epsilon_greedy_success, epsilon_greedy_on_q_star, has_exact_model
    from .sweeping import sweepable_params

    base = HParams() if base is None else base
    config = _plain(config)
    hp = base.replace(**{k: v for k, v in config.items() if k in HParams.__dataclass_fields__})
    if not has_exact_model(env, params) or hp.exploration != 0 or hp.epsilon_schedule != 0:
        return None
    p = params.replace(**{k: v for k, v in config.items() if k in sweepable_params(params)})
    if not has_exact_model(env, p):
        return None
    limit = epsilon_greedy_on_q_star(env, p, float(hp.gamma), float(hp.epsilon), int(hp.max_steps))
    if not bound_holds(config, base):
        return ExactReferences(tuple(limit), None)
    return ExactReferences(tuple(limit), best_epsilon_greedy_success(env, p, float(hp.epsilon), int(hp.max_steps)))


class ReferenceCache:
    """:func:`exact_references` per configuration, computed once and kept in
    ``path`` (a sweep folder's ``optima.json``) under the sweep's config
    ``digest``, with the printed report; a cache of another sweep (e.g.
    before ``--overwrite``) or of another :data:`CACHE_VERSION` is ignored.

    Args:
      env, params: the sweep's world and base params (None: answer from the
        cache only).
      path, digest: where to keep it and the sweep it belongs to (None: in memory).
      base: the HParams of the fields not swept (default ``HParams()``).
    """

    def __init__(self, env, params, path=None, digest=None, base=None):
        from .hparams import HParams

        self.env, self.params, self.path, self.digest = env, params, path, digest
        self.base = HParams() if base is None else base
        self.cache, self.report, self.changed = {}, None, False
        if path and digest and os.path.isfile(path):
            try:
                with open(path) as f:
                    stored = json.load(f)
                if (isinstance(stored, dict) and stored.get("config_digest") == digest
                        and stored.get("version") == CACHE_VERSION):
                    self.cache = dict(stored.get("optima", {}))
                    self.report = stored.get("report")
            except (OSError, ValueError):
                pass

    def set_report(self, lines) -> None:
        """Keep the printed report beside the references."""
        self.report, self.changed = list(lines), True

    @staticmethod
    def key(config: dict) -> str:
        return json.dumps(dict(sorted(_plain(config).items())))

    def __call__(self, config: dict) -> ExactReferences | None:
        """The references of ``config`` (from the cache, else computed and kept)."""
        key = self.key(config)
        value = self.cache.get(key, "missing")
        if value is None:
            return None
        if isinstance(value, list) and len(value) == 3:  # older caches (2 numbers) are computed again
            return ExactReferences((value[0], value[1]), value[2] if bound_holds(config, self.base) else None)
        if self.env is None:
            return None
        refs = exact_references(self.env, self.params, config, self.base)
        self.cache[key] = None if refs is None else [refs.limit[0], refs.limit[1], refs.bound]
        self.changed = True
        return refs

    def save(self) -> None:
        """Write the cache atomically (when it changed and has a folder); a cache only: errors are ignored."""
        if not (self.changed and self.path and self.digest and os.path.isdir(os.path.dirname(self.path) or ".")):
            return
        from .files import write_atomic

        content = {"config_digest": self.digest, "version": CACHE_VERSION, "optima": self.cache,
                   "report": self.report}

        def write(p):
            with open(p, "w") as f:
                json.dump(content, f, indent=1, sort_keys=True)

        try:
            write_atomic(self.path, write)
        except OSError:
            pass


def figure_references(ds, by: str, select: dict, cache: ReferenceCache | None = None) -> dict:
    """``{"success": {value of by: epsilon-greedy on Q*}, "length": {...}, "bound":
    {value of by: best epsilon-greedy}}`` for a figure over ``by`` with the
    other swept dims at ``select`` (None entries where no cache is given; no
    bound entry for a value with track memory)."""
    if cache is None:
        return {"success": None, "length": None, "bound": None}
    out = {"success": {}, "length": {}, "bound": {}}
    for v in ds[by].values:
        config = _plain({**select, by: v})
        refs = cache(config)
        if refs is not None:
            out["success"][config[by]], out["length"][config[by]] = refs.limit
            if refs.bound is not None:  # (learning_curves notes why a track-memory curve has none)
                out["bound"][config[by]] = refs.bound
    return out
