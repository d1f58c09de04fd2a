"""Optional TensorBoard and W&B sinks (``ignt_jax.io.sinks``): what they write, read back."""

import struct
import sys

import pytest

from ignt_jax.io.sinks import make_sinks, optional_import, scalars

ROWS = [
    {"algo": "vdn", "seed": 0, "chunk": 1, "env_steps": 412, "eval_return": 1.5, "loss": ""},
    {"algo": "vdn", "seed": 1, "chunk": 1, "env_steps": 500, "eval_return": -2.0, "loss": 0.25},
    {"algo": "vdn", "seed": 0, "chunk": 2, "env_steps": 900, "eval_return": 3.0, "loss": 0.5},
]


def test_scalars_keep_numbers_only():
    assert scalars({**ROWS[0], "eval_win_rate": "0.25"}) == {
        "eval_return": 1.5,
        "eval_win_rate": 0.25,
    }


def test_no_sinks_by_default(tmp_path):
    assert make_sinks(tmp_path) == []
    assert not any(tmp_path.iterdir())


def test_a_missing_package_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import fails
    with pytest.raises(ImportError, match=r"--tensorboard needs .*pip install 'ignt-jax\[log\]'"):
        optional_import("tensorboardX", "--tensorboard")


def read_events(path):
    """Scalars of one TensorBoard event file, parsed from its TFRecord framing (uint64
    length, uint32 crc, payload, uint32 crc) with the Event protobuf: ``[(tag, step, value)]``."""
    from tensorboardX.proto import event_pb2

    data, out, at = path.read_bytes(), [], 0
    while at < len(data):
        (length,) = struct.unpack("<Q", data[at : at + 8])
        event = event_pb2.Event.FromString(data[at + 12 : at + 12 + length])
        at += 12 + length + 4
        out += [(v.tag, event.step, v.simple_value) for v in event.summary.value]
    return out


def test_tensorboard_events_read_back(tmp_path):
    pytest.importorskip("tensorboardX")
    (sink,) = make_sinks(tmp_path, tensorboard=True)
    sink.write(ROWS)
    sink.close()
    seeds = sorted(p.name for p in (tmp_path / "tensorboard").iterdir())
    assert seeds == ["seed_0", "seed_1"]
    (file0,) = (tmp_path / "tensorboard" / "seed_0").glob("events.out.tfevents.*")
    (file1,) = (tmp_path / "tensorboard" / "seed_1").glob("events.out.tfevents.*")
    assert sorted(read_events(file0)) == [
        ("eval_return", 412, 1.5),
        ("eval_return", 900, 3.0),
        ("loss", 900, 0.5),  # the blank cell is not logged
    ]
    assert sorted(read_events(file1)) == [("eval_return", 500, -2.0), ("loss", 500, 0.25)]


def read_wandb_history(path):
    """The ``history`` rows of an offline W&B run file: a header of 7 bytes, then 32 KiB blocks
    of LevelDB-log records (uint32 crc, uint16 length, uint8 type: 1 full, 2 first, 3 middle,
    4 last) whose payloads are ``Record`` protobufs. ``[{key: value}]``."""
    import json

    from wandb.proto import wandb_internal_pb2

    data, at, pending, rows = path.read_bytes(), 7, b"", []
    block = 32768
    while at + 7 <= len(data):
        if block - at % block < 7:  # a block's tail too short for a header is padding
            at += block - at % block
            continue
        _, length, kind = struct.unpack("<IHB", data[at : at + 7])
        pending += data[at + 7 : at + 7 + length]
        at += 7 + length
        if kind in (1, 4):
            record = wandb_internal_pb2.Record.FromString(pending)
            pending = b""
            if record.WhichOneof("record_type") == "history":
                items = record.history.item
                row = {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items}
                rows.append({k: v for k, v in row.items() if not k.startswith("_")})
    return rows


def test_wandb_offline_runs_one_per_seed_read_back(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_SILENT", "true")
    (sink,) = make_sinks(tmp_path / "run", wandb=True, config={"algo": "vdn"})
    sink.write(ROWS)
    first = sink.runs["0"]
    assert first.config["algo"] == "vdn" and first.group == "run"
    ids = {seed: run.id for seed, run in sink.runs.items()}
    sink.close()
    for seed, rows in (("0", [ROWS[0], ROWS[2]]), ("1", [ROWS[1]])):
        (run_dir,) = (tmp_path / "run" / "wandb").glob(f"offline-run-*-{ids[seed]}")
        (events,) = run_dir.glob("*.wandb")
        expected = [{"env_steps": r["env_steps"], **scalars(r)} for r in rows]
        assert read_wandb_history(events) == expected
