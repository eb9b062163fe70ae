"""jaxqnav.tracking: loggers called per chunk and per sweep, read back independently."""

import csv
import json

import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav import tracking
from jaxqnav.cli import main


def _sweep(logger=None, out=None):
    env, params = jq.make("TeleportGrid-10x10")
    return jq.sweep(env, params, grid={"alpha": [0.1, 0.5], "gamma": [0.9]}, num_seeds=3, num_episodes=12,
                    hp=jq.HParams(epsilon=0.1, max_steps=20), chunk_agents=2, out=out, logger=logger,
                    progress=False)


class _Recorder:
    def __init__(self):
        self.chunks, self.sweeps, self.closed = [], [], False

    def log_chunk(self, record):
        self.chunks.append(dict(record))

    def log_sweep(self, ds):
        self.sweeps.append(ds)

    def close(self):
        self.closed = True


def test_logging_never_changes_results_and_sees_every_chunk(tmp_path):
    plain = _sweep()
    rec = _Recorder()
    logged = _sweep(rec, out=str(tmp_path / "run"))
    for name in plain.data_vars:
        np.testing.assert_array_equal(plain[name].values, logged[name].values, name)
    assert [c["chunk"] for c in rec.chunks] == [0, 1, 2] and len(rec.sweeps) == 1
    assert sum(c["agent_steps"] for c in rec.chunks) == int(plain["length"].sum())
    assert [(c["agent_start"], c["agent_stop"]) for c in rec.chunks] == [(0, 2), (2, 4), (4, 6)]
    # chunk 1 holds agents 2-3: config alpha=0.1 seed 2 and alpha=0.5 seed 0
    by_hand = np.concatenate([plain["success"].values[0, 0, 2:], plain["success"].values[1, 0, :1]])
    assert rec.chunks[1]["mean_success"] == pytest.approx(float(by_hand.mean()))
    # a resumed sweep computes (and logs) nothing more
    again = _Recorder()
    _sweep(again, out=str(tmp_path / "run"))
    assert again.chunks == [] and len(again.sweeps) == 1


def _curves_by_hand(ds):
    mean = ds["success"].astype(float).mean("seed")
    return {(float(a), e): float(mean.sel(alpha=a, gamma=0.9)[e]) for a in ds["alpha"].values
            for e in range(ds.sizes["episode"])}


def test_jsonl_and_csv_curves_are_the_seed_means(tmp_path):
    ds = _sweep()
    expected = _curves_by_hand(ds)
    for kind in ("jsonl", "csv"):
        logger = tracking.make_logger(kind, str(tmp_path / kind))
        _sweep(logger)
        logger.close()
        if kind == "jsonl":
            rows = [json.loads(line) for line in (tmp_path / kind / "curves.jsonl").read_text().splitlines()]
            chunks = [json.loads(line) for line in (tmp_path / kind / "chunks.jsonl").read_text().splitlines()]
        else:
            with open(tmp_path / kind / "curves.csv") as f:
                rows = list(csv.DictReader(f))
            with open(tmp_path / kind / "chunks.csv") as f:
                chunks = list(csv.DictReader(f))
        got = {(float(r["alpha"]), int(r["episode"])): float(r["success"]) for r in rows}
        assert got.keys() == expected.keys()
        assert all(got[k] == pytest.approx(v) for k, v in expected.items())
        assert len(chunks) == 3


def test_tensorboard_events_read_back_with_tensorboards_reader(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = tracking.make_logger("tensorboard", str(tmp_path / "tb"))
    ds = _sweep(logger)
    logger.close()
    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert "success/alpha=0.1,gamma=0.9" in tags and "chunk/agent_steps" in tags
    expected = _curves_by_hand(ds)
    got = [(e.step, e.value) for e in acc.Scalars("success/alpha=0.5,gamma=0.9")]
    assert [s for s, _ in got] == list(range(12))
    assert all(v == pytest.approx(expected[(0.5, s)], abs=1e-6) for s, v in got)
    assert sum(e.value for e in acc.Scalars("chunk/agent_steps")) == int(ds["length"].sum())


def test_bad_loggers(tmp_path, capsys):
    with pytest.raises(ValueError, match="logger: object has no log_chunk"):
        _sweep(object())
    with pytest.raises(ValueError, match="--log: unknown logger 'mlflow'; valid: jsonl, csv, tensorboard, wandb"):
        tracking.make_logger("mlflow", str(tmp_path))
    out = tmp_path / "cli"
    assert main(["sweep", "--preset", "smoke", "--out", str(out), "--log", "mlflow", "-q"]) == 2
    err = capsys.readouterr().err
    assert "--log: unknown logger 'mlflow'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def read_wandb_records(path):
    """The protobuf records of a W&B run file (``run-*.wandb``), read here from its format: a
    7-byte header (``:W&B``, a 2-byte magic, a version byte), then LevelDB-log blocks of 32 KiB
    holding records (4-byte checksum, 2-byte length, 1-byte type: 1 full, 2 first, 3 middle,
    4 last)."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = open(path, "rb").read()
    assert data[:4] == b":W&B"
    pos, block, out, pending = 7, 32768, [], b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        length, kind = int.from_bytes(data[pos + 4:pos + 6], "little"), data[pos + 6]
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == 1:
            out.append(chunk)
        elif kind == 2:
            pending = chunk
        elif kind == 3:
            pending += chunk
        elif kind == 4:
            out.append(pending + chunk)
    records = []
    for raw in out:
        r = pb.Record()
        r.ParseFromString(raw)
        records.append(r)
    return records


def test_wandb_offline_run_read_back(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = tracking.make_logger("wandb", str(tmp_path / "wb"))
    ds = _sweep(logger)
    logger.close()
    import time

    (path,) = (tmp_path / "wb").glob("wandb/offline-run-*/run-*.wandb")
    deadline = time.time() + 60
    while True:  # W&B's writer process flushes on its own; under load give it time
        history, config = [], {}
        for r in read_wandb_records(path):
            kind = r.WhichOneof("record_type")
            items = None
            if kind == "history":
                items = r.history.item
            elif kind == "request" and r.request.WhichOneof("request_type") == "partial_history":
                items = r.request.partial_history.item
            if items is not None:
                history.append({"/".join(i.nested_key) or i.key: json.loads(i.value_json) for i in items})
            if kind == "config":
                config.update({i.key: json.loads(i.value_json) for i in r.config.update})
        chunks = [h for h in history if "chunk/agent_steps" in h]
        if (len(chunks) >= 3 and "grid" in config) or time.time() > deadline:
            break
        time.sleep(1)
    assert [h["chunk"] for h in chunks] == [0, 1, 2]
    assert sum(h["chunk/agent_steps"] for h in chunks) == int(ds["length"].sum())
    expected = _curves_by_hand(ds)
    curve = {h["episode"]: h["success/alpha=0.5,gamma=0.9"] for h in history if "episode" in h}
    assert sorted(curve) == list(range(12))
    assert all(curve[e] == pytest.approx(expected[(0.5, e)]) for e in curve)
    assert config["grid"] == {"alpha": [0.1, 0.5], "gamma": [0.9]} and config["env"] == "TeleportGrid-10x10-v0"


@pytest.mark.parametrize("kind", ["tensorboard", "wandb"])
def test_a_missing_extra_is_named(kind, tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == kind else real(name, *a))
    out = tmp_path / "run"
    assert main(["sweep", "--preset", "smoke", "--out", str(out), "--log", kind, "-q"]) == 2
    err = capsys.readouterr().err
    assert f"the {kind} package is missing; pip install 'jaxqnav[{kind}]'" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
