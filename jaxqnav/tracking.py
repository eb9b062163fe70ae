"""Experiment tracking: a sweep reports to a logger once per finished chunk and once at its end.

A logger is any object with ``log_chunk(record)``, ``log_sweep(ds)`` and ``close()``
(:class:`Logger`). ``jq.sweep(..., logger=...)`` calls ``log_chunk`` after each chunk is
computed (and, with ``out``, written), with a dict of plain numbers (:func:`chunk_record`), and
``log_sweep`` once with the finished Dataset; loggers never see or touch the jitted step, so
logging cannot change a result (tested: the same bits with and without one).

Built in (:func:`make_logger`, ``jaxqnav sweep --log KIND``), each writing under a folder:

* ``"jsonl"``: ``chunks.jsonl`` (one JSON object per chunk) and ``curves.jsonl`` (one object per
  configuration and episode: the mean over seeds of success, return, length, collisions);
* ``"csv"``: ``chunks.csv`` and ``curves.csv`` with the same fields;
* ``"tensorboard"``: TensorBoard event files (needs the ``tensorboard`` package,
  ``pip install "jaxqnav[tensorboard]"``): scalars ``chunk/<field>`` at step = chunk index and
  ``<metric>/<configuration>`` at step = episode, one tag per configuration
  (``success/alpha=0.1,gamma=0.95``).
* ``"wandb"``: a Weights & Biases run (``pip install "jaxqnav[wandb]"``), the same keys, the
  chunk fields against ``chunk`` and the curves against ``episode`` (``define_metric``), the
  sweep's grid, base hyperparameters and env in the run's config. Offline unless ``WANDB_MODE``
  says otherwise (files under the folder; ``wandb sync`` uploads them), so a sweep never waits on
  the network or a login prompt.
"""

from __future__ import annotations

import csv
import json
import os
import time
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["Logger", "make_logger", "chunk_record", "curve_records", "curves_by_episode", "JsonLinesLogger", "CsvLogger",
           "TensorBoardLogger", "WandbLogger", "KINDS", "EXTRAS"]

KINDS = ("jsonl", "csv", "tensorboard", "wandb")
CURVE_METRICS = ("success", "return", "length", "collisions")


@runtime_checkable
class Logger(Protocol):
    """What :func:`jaxqnav.sweep` calls (see the module docstring)."""

    def log_chunk(self, record: Mapping[str, Any]) -> None: ...

    def log_sweep(self, ds) -> None: ...

    def close(self) -> None: ...


def chunk_record(index: int, num_chunks: int, start: int, stop: int, part: Mapping[str, np.ndarray],
                 seconds: float) -> dict[str, Any]:
    """The numbers a logger gets for one finished chunk of agents ``[start, stop)``: its index,
    agents, agent-steps, seconds, agent-steps per second and the means over its agents and
    episodes of each recorded metric (and of the test phase, where the sweep has one)."""
    steps = int(np.asarray(part["length"]).sum(dtype=np.int64))
    record = {"chunk": int(index), "num_chunks": int(num_chunks), "agent_start": int(start),
              "agent_stop": int(stop), "agent_steps": steps, "seconds": float(seconds),
              "agent_steps_per_second": float(steps / seconds) if seconds > 0 else float("nan")}
    for name in CURVE_METRICS + ("greedy_success", "greedy_success_mean"):
        if name in part:
            record[f"mean_{name}"] = float(np.mean(np.asarray(part[name], np.float64)))
    return record


def _label(coords: Mapping[str, Any]) -> str:
    return ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in coords.items()) or "all"


def curve_records(ds) -> list[dict[str, Any]]:
    """One dict per configuration and episode of a sweep Dataset: the configuration's coordinates,
    ``episode`` and the mean over seeds of each metric (a learning curve, as ``jaxqnav plot``
    draws it)."""
    dims = [d for d in ds["success"].dims if d not in ("seed", "episode")]
    means = {m: ds[m].astype("float64").mean("seed").transpose(*dims, "episode").values
             for m in CURVE_METRICS if m in ds}
    out = []
    for index in np.ndindex(*[ds.sizes[d] for d in dims]):
        coords = {d: ds[d].values[i].item() for d, i in zip(dims, index)}
        for e in range(ds.sizes["episode"]):
            out.append({**coords, "episode": e, **{m: float(v[index + (e,)]) for m, v in means.items()}})
    return out


def curves_by_episode(ds) -> list[dict[str, float]]:
    """Per episode ``e`` (list index), ``{"<metric>/<configuration>": mean over seeds}``: the
    curves of :func:`curve_records` keyed as the TensorBoard and W&B loggers name them
    (``success/alpha=0.1,gamma=0.95``)."""
    dims = [d for d in ds["success"].dims if d not in ("seed", "episode")]
    out: list[dict[str, float]] = [{} for _ in range(ds.sizes["episode"])]
    for row in curve_records(ds):
        label = _label({d: row[d] for d in dims})
        out[row["episode"]].update({f"{m}/{label}": row[m] for m in CURVE_METRICS if m in row})
    return out


class _FileLogger:
    """Writes under ``folder``, created on the first record (a sweep refused before it computes
    anything leaves nothing behind)."""

    def __init__(self, folder: str):
        self.folder = str(folder)

    def _path(self, name: str) -> str:
        os.makedirs(self.folder, exist_ok=True)
        return os.path.join(self.folder, name)

    def close(self) -> None:
        pass


class JsonLinesLogger(_FileLogger):
    """``chunks.jsonl`` and ``curves.jsonl`` in ``folder`` (appended: a resumed sweep adds the
    chunks it computes)."""

    def log_chunk(self, record):
        with open(self._path("chunks.jsonl"), "a", encoding="utf-8") as f:
            f.write(json.dumps(dict(record)) + "\n")

    def log_sweep(self, ds):
        from .files import write_atomic

        rows = curve_records(ds)
        write_atomic(self._path("curves.jsonl"),
                     lambda tmp: open(tmp, "w", encoding="utf-8").write("".join(json.dumps(r) + "\n" for r in rows)))


class CsvLogger(_FileLogger):
    """``chunks.csv`` and ``curves.csv`` in ``folder``."""

    def log_chunk(self, record):
        path = self._path("chunks.csv")
        new = not os.path.exists(path)
        with open(path, "a", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(record))
            if new:
                writer.writeheader()
            writer.writerow(dict(record))

    def log_sweep(self, ds):
        from .files import write_atomic

        rows = curve_records(ds)

        def write(tmp):
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["episode"])
                writer.writeheader()
                writer.writerows(rows)

        write_atomic(self._path("curves.csv"), write)


class TensorBoardLogger(_FileLogger):
    """TensorBoard event files in ``folder`` (see the module docstring for the tags)."""

    def __init__(self, folder: str):
        try:
            from tensorboard.compat.proto.event_pb2 import Event
            from tensorboard.compat.proto.summary_pb2 import Summary
            from tensorboard.summary.writer.event_file_writer import EventFileWriter
        except ImportError:
            raise ValueError("--log tensorboard: the tensorboard package is missing; pip install "
                             "'jaxqnav[tensorboard]' (or pip install tensorboard)") from None
        super().__init__(folder)
        self._event, self._summary, self._writer_class = Event, Summary, EventFileWriter
        self._writer = None

    def _scalar(self, tag: str, value: float, step: int) -> None:
        if self._writer is None:
            self._writer = self._writer_class(os.path.dirname(self._path("x")))
        summary = self._summary(value=[self._summary.Value(tag=tag, simple_value=float(value))])
        self._writer.add_event(self._event(wall_time=time.time(), step=int(step), summary=summary))

    def log_chunk(self, record):
        for k, v in record.items():
            if k != "chunk" and isinstance(v, (int, float)):
                self._scalar(f"chunk/{k}", v, record["chunk"])
        self._writer.flush()

    def log_sweep(self, ds):
        for e, values in enumerate(curves_by_episode(ds)):
            for tag, value in values.items():
                self._scalar(tag, value, e)
        if self._writer is not None:
            self._writer.flush()

    def close(self):
        if self._writer is not None:
            self._writer.close()


class WandbLogger(_FileLogger):
    """A Weights & Biases run under ``folder`` (see the module docstring)."""

    def __init__(self, folder: str, project: str = "jaxqnav"):
        try:
            import wandb
        except ImportError:
            raise ValueError("--log wandb: the wandb package is missing; pip install 'jaxqnav[wandb]' "
                             "(or pip install wandb)") from None
        super().__init__(folder)
        self._wandb, self._project, self._run = wandb, project, None

    def _start(self):
        if self._run is None:
            mode = os.environ.get("WANDB_MODE", "offline")
            self._run = self._wandb.init(project=self._project, dir=os.path.dirname(self._path("x")), mode=mode,
                                         reinit="create_new")
            self._run.define_metric("chunk")
            self._run.define_metric("chunk/*", step_metric="chunk")
            self._run.define_metric("episode")
            for m in CURVE_METRICS:
                self._run.define_metric(f"{m}/*", step_metric="episode")
        return self._run

    def log_chunk(self, record):
        run = self._start()
        run.log({"chunk": record["chunk"], **{f"chunk/{k}": v for k, v in record.items()
                                              if k != "chunk" and isinstance(v, (int, float))}})

    def log_sweep(self, ds):
        run = self._start()
        dims = [d for d in ds["success"].dims if d not in ("seed", "episode")]
        run.config.update({"env": ds.attrs.get("env", ""), "grid": {d: ds[d].values.tolist() for d in dims},
                           "base_hparams": ds.attrs.get("base_hparams", ""),
                           "num_seeds": int(ds.sizes["seed"]), "num_episodes": int(ds.sizes["episode"])},
                          allow_val_change=True)
        for e, values in enumerate(curves_by_episode(ds)):
            run.log({"episode": e, **values})

    def close(self):
        if self._run is not None:
            self._run.finish()
            self._run = None


# the optional extra each kind needs (None: built in)
EXTRAS = {"jsonl": None, "csv": None, "tensorboard": "tensorboard", "wandb": "wandb"}


def make_logger(kind: str, folder: str) -> Logger:
    """A built-in logger of ``kind`` (one of :data:`KINDS`) writing under ``folder``.

    Raises:
      ValueError: an unknown kind (listing them), or a kind whose package is missing (naming
        the extra to install).
    """
    loggers = {"jsonl": JsonLinesLogger, "csv": CsvLogger, "tensorboard": TensorBoardLogger, "wandb": WandbLogger}
    if kind not in loggers:
        raise ValueError(f"--log: unknown logger {kind!r}; valid: {', '.join(KINDS)}")
    return loggers[kind](folder)
