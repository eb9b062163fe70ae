"""jaxqnav: tabular Q-learning navigation agents by the thousand in one JAX batch.

Public API (see the README for a tour)::

    jq.use_cpu_cores()                    # optional: one JAX CPU device per core (before any JAX work)
    env, params = jq.make("TeleportGrid-10x10")
    out = jq.train(env, params, jq.HParams(alpha=0.1), jax.random.key(0), num_episodes=2000)
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.5]}, num_seeds=100, num_episodes=500)
    env, params = jq.make_from(ds)        # the env a sweep ran, from its Dataset
"""

from ._devices import use_cpu_cores
from .envs import Environment, GridParams, GridSpec, GridState, GridWorld, make, registered
from .hparams import HParams
from .training import TrainOutput, train
from .sweeping import run_batch, seed_key, sweep
from .evaluation import EvalResult, evaluate, rollout
from .heatmap import success_heatmap
from .results import load, make_from
from .summary import summarize
from .policies import export_policies, greedy_policy
from . import planning

__version__ = "0.1.0"

__all__ = [
    "Environment",
    "EvalResult",
    "GridParams",
    "GridSpec",
    "GridState",
    "GridWorld",
    "HParams",
    "TrainOutput",
    "make",
    "evaluate",
    "export_policies",
    "greedy_policy",
    "load",
    "make_from",
    "registered",
    "planning",
    "rollout",
    "run_batch",
    "seed_key",
    "success_heatmap",
    "summarize",
    "sweep",
    "train",
    "use_cpu_cores",
]
