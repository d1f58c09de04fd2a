"""Checkpoint roundtrip, atomicity, retention and mismatch errors."""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization, struct

from ignt_jax.io import checkpoint as ckpt
from ignt_jax.io.checkpoint import (
    latest_checkpoint,
    load_metadata,
    restore_checkpoint,
    save_checkpoint,
)


class Transition(NamedTuple):
    obs: jax.Array
    done: jax.Array


@struct.dataclass
class Carry:
    params: dict
    opt: tuple
    buffer: Transition
    key: jax.Array  # typed key
    raw_key: jax.Array  # legacy uint32 key
    step: jax.Array
    nothing: None = None


def make_carry(seed: int) -> Carry:
    """A carry mixing every leaf kind the driver checkpoints; values depend on ``seed``."""
    k = jax.random.key(seed)
    k1, k2, k3 = jax.random.split(k, 3)
    return Carry(
        params={
            "dense": {
                "kernel": jax.random.normal(k1, (3, 4)),
                "bias": jnp.arange(4, dtype=jnp.bfloat16) / 3 + seed,
            },
            "count": np.int64(7 + seed),
        },
        opt=(jnp.full((2,), seed, jnp.int32), jnp.array([True, False, seed % 2 == 0])),
        buffer=Transition(
            obs=jax.random.uniform(k2, (2, 5), dtype=jnp.float16),
            done=jnp.zeros((2,), bool).at[seed % 2].set(True),
        ),
        key=jax.random.split(k3, 4),  # [4] typed keys, like a seed axis
        raw_key=jax.random.PRNGKey(seed + 100),
        step=jnp.asarray(seed * 10, jnp.uint32),
    )


def assert_bit_exact(a, b) -> None:
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb, strict=True):
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            assert isinstance(y, jax.Array)
            assert y.dtype == x.dtype
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()


def test_roundtrip_bit_exact(tmp_path):
    saved = make_carry(1)
    path = save_checkpoint(tmp_path, 1200, saved, {"algo": "qmix", "seeds": [0, 1]})
    assert path == tmp_path / "ckpt_000001200.msgpack"
    restored = restore_checkpoint(path, make_carry(0))
    assert_bit_exact(restored, saved)
    assert isinstance(restored, Carry) and isinstance(restored.buffer, Transition)
    assert isinstance(restored.params["dense"]["kernel"], jax.Array)
    assert isinstance(restored.params["count"], np.int64)
    assert restored.params["dense"]["bias"].dtype == jnp.bfloat16
    # Restored typed keys are usable keys, and give the same stream as the originals.
    np.testing.assert_array_equal(
        jax.random.uniform(restored.key[2]), jax.random.uniform(saved.key[2])
    )
    assert load_metadata(path) == {"algo": "qmix", "seeds": [0, 1]}


def test_roundtrip_other_key_impl_and_python_scalars(tmp_path):
    tree = {"k": jax.random.key(3, impl="rbg"), "lr": 0.5, "n": 3, "flag": True}
    path = save_checkpoint(tmp_path, 0, tree, {})
    target = {"k": jax.random.key(0, impl="rbg"), "lr": 0.0, "n": 0, "flag": False}
    out = restore_checkpoint(path, target)
    assert out["lr"] == 0.5 and out["n"] == 3 and out["flag"] is True
    assert_bit_exact(out, tree)


def test_latest_checkpoint(tmp_path):
    assert latest_checkpoint(tmp_path / "missing") is None
    assert latest_checkpoint(tmp_path) is None
    for step in (5, 100, 20):
        save_checkpoint(tmp_path, step, make_carry(step), {"step": step}, keep=5)
    step, path = latest_checkpoint(tmp_path)
    assert step == 100 and path == tmp_path / "ckpt_000000100.msgpack"
    assert load_metadata(path) == {"step": 100}


def test_retention_keeps_newest(tmp_path):
    for step in range(0, 60, 10):
        save_checkpoint(tmp_path, step, make_carry(0), {}, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ckpt_000000040.json",
        "ckpt_000000040.msgpack",
        "ckpt_000000050.json",
        "ckpt_000000050.msgpack",
    ]
    with pytest.raises(ValueError, match="keep"):
        save_checkpoint(tmp_path, 60, make_carry(0), {}, keep=0)


@pytest.mark.parametrize("fail_on_call", [1, 2])  # 1: sidecar rename fails; 2: msgpack rename
def test_crash_mid_write_keeps_previous(tmp_path, monkeypatch, fail_on_call):
    good = make_carry(1)
    save_checkpoint(tmp_path, 10, good, {"v": 1})
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    real_replace = os.replace
    calls = []

    def flaky_replace(src, dst):
        calls.append(dst)
        if len(calls) == fail_on_call:
            raise OSError("simulated crash")
        real_replace(src, dst)

    monkeypatch.setattr(ckpt.os, "replace", flaky_replace)
    with pytest.raises(OSError, match="simulated crash"):
        save_checkpoint(tmp_path, 20, make_carry(2), {"v": 2})
    monkeypatch.undo()

    assert latest_checkpoint(tmp_path) == (10, tmp_path / "ckpt_000000010.msgpack")
    assert not list(tmp_path.glob("*.tmp")), "temp files must be cleaned up"
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.suffix == ".msgpack"} == {
        k: v for k, v in before.items() if k.endswith(".msgpack")
    }
    assert load_metadata(tmp_path / "ckpt_000000010.msgpack") == {"v": 1}
    assert_bit_exact(restore_checkpoint(tmp_path / "ckpt_000000010.msgpack", make_carry(0)), good)
    # The next successful save clears any sidecar orphaned by the crash.
    save_checkpoint(tmp_path, 30, make_carry(3), {"v": 3}, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "ckpt_000000010.json",
        "ckpt_000000010.msgpack",
        "ckpt_000000030.json",
        "ckpt_000000030.msgpack",
    ]


def test_leftover_temp_file_is_ignored(tmp_path):
    save_checkpoint(tmp_path, 10, make_carry(0), {})
    # A process killed before its rename leaves only a temp file behind.
    (tmp_path / ".ckpt_000000020.msgpack.abc123.tmp").write_bytes(b"\x00partial")
    assert latest_checkpoint(tmp_path)[0] == 10


def test_bad_metadata_writes_nothing(tmp_path):
    with pytest.raises(TypeError):
        save_checkpoint(tmp_path, 1, make_carry(0), {"bad": object()})
    assert list(tmp_path.iterdir()) == []


def test_unsupported_leaf_names_path(tmp_path):
    with pytest.raises(TypeError, match="'a/name'"):
        save_checkpoint(tmp_path, 1, {"a": {"name": "text"}}, {})


def test_sidecar_is_readable_json(tmp_path):
    path = save_checkpoint(tmp_path, 3, {"x": jnp.ones(2)}, {"config": {"lr": 1e-3}})
    sidecar = json.loads(path.with_suffix(".json").read_text())
    raw = path.read_bytes()
    # Format 3: magic, the leaves' blobs, the msgpack header, its length, then the sha256 of
    # everything before it.
    assert raw.startswith(b"IGNTCKP3")
    assert raw[-32:] == hashlib.sha256(raw[:-32]).digest()
    assert sidecar == {
        "format": 3,
        "step": 3,
        "sha256": hashlib.sha256(raw[:-32]).hexdigest(),
        "compression": "zlib",
        "metadata": {"config": {"lr": 1e-3}},
    }
    n = int.from_bytes(raw[-40:-32], "little")
    header = serialization.msgpack_restore(raw[-40 - n : -40])
    dtype, shape, offset, length = header["leaves"]["x"]
    assert (dtype, shape, header["step"]) == ("float32", [2], 3)
    x = np.frombuffer(zlib.decompress(raw[offset : offset + length]), np.float32)
    assert x.tolist() == [1.0, 1.0]


def test_format_2_checkpoints_still_load(tmp_path):
    """The previous format: one msgpack map whose body is the zlib'd msgpack of the state."""
    tree = {"w": np.arange(3.0), "k": None}
    body = zlib.compress(serialization.msgpack_serialize({"typed_keys": {}, "state": tree}))
    digest = hashlib.sha256(body).hexdigest()
    header = {"format": 2, "step": 4, "sha256": digest, "compression": "zlib"}
    path = tmp_path / "ckpt_000000004.msgpack"
    path.write_bytes(serialization.msgpack_serialize(header | {"body": body}))
    path.with_suffix(".json").write_text(json.dumps(header | {"metadata": {}}))
    out = restore_checkpoint(path, {"w": np.zeros(3), "k": None})
    np.testing.assert_array_equal(out["w"], tree["w"])
    raw = bytearray(path.read_bytes())
    raw[raw.find(body) + len(body) // 2] ^= 0x10
    path.write_bytes(bytes(raw))
    with pytest.raises(ckpt.CheckpointError, match="damaged"):
        restore_checkpoint(path, {"w": np.zeros(3), "k": None})


def test_strided_views_are_saved_as_their_values(tmp_path):
    """A replay cut to its filled slots is saved from a numpy view of the device buffer."""
    full = np.arange(2 * 6 * 3, dtype=np.float32).reshape(2, 6, 3)
    view = full[:, :4]
    assert not view.flags.c_contiguous
    path = save_checkpoint(tmp_path, 1, {"obs": view}, {})
    np.testing.assert_array_equal(
        restore_checkpoint(path, {"obs": np.zeros((2, 4, 3), np.float32)})["obs"], view
    )


def test_fill_receives_a_large_leaf_in_bounded_ordered_pieces(tmp_path, monkeypatch):
    monkeypatch.setattr(ckpt, "_PIECE_BYTES", 3 * 5 * 4)  # 3 rows of [5] float32 per piece
    obs = np.random.default_rng(0).normal(size=(2, 7, 5)).astype(np.float32)
    tree = {"obs": obs, "w": jnp.ones(3)}
    path = save_checkpoint(tmp_path, 1, tree, {})
    seen = []

    def fill(leaf_path, pieces):
        out = np.zeros(obs.shape, obs.dtype)
        for (i, j), block in pieces:
            seen.append((leaf_path, i, j, block.shape))
            out[i, j : j + len(block)] = block
        return out

    target = {"obs": jax.ShapeDtypeStruct(obs.shape, obs.dtype), "w": jnp.zeros(3)}
    out = restore_checkpoint(path, target, fill=fill)
    np.testing.assert_array_equal(out["obs"], obs)
    np.testing.assert_array_equal(out["w"], np.ones(3))
    assert [(i, j, s) for _, i, j, s in seen] == [
        (i, j, (min(3, 7 - j), 5)) for i in range(2) for j in (0, 3, 6)
    ]


def test_compression_is_lossless_and_shrinks_repeated_padding(tmp_path):
    padded = {"obs": np.repeat(np.random.default_rng(0).normal(size=(1, 8, 80)), 120, axis=0)}
    small = save_checkpoint(tmp_path / "z", 1, padded, {})
    plain = save_checkpoint(tmp_path / "p", 1, padded, {}, compress=False)
    assert small.stat().st_size < plain.stat().st_size / 10
    assert_bit_exact(restore_checkpoint(small, padded), padded)


def test_default_keeps_only_the_latest_and_never_prunes_later_steps(tmp_path):
    save_checkpoint(tmp_path, 500, make_carry(5), {})  # e.g. an older, longer run's
    for step in (10, 20):
        save_checkpoint(tmp_path, step, make_carry(0), {})
    assert [s for s, _ in ckpt.list_checkpoints(tmp_path)] == [20, 500]
    assert len(list(tmp_path.glob("*.json"))) == 2


def flip_exponent_bit(path, value: np.float32) -> None:
    """Flip the lowest exponent bit of the stored float32 ``value`` (its last occurrence; the
    checkpoint must be uncompressed for the value to be found)."""
    data = bytearray(path.read_bytes())
    at = data.rfind(value.tobytes())
    assert at >= 0
    data[at + 2] ^= 0x80  # little-endian: bit 23 (the exponent's lowest) is byte 2's top bit
    path.write_bytes(bytes(data))


def flip_a_bit_of_the_body(path) -> None:
    """Flip one bit in the middle of the (compressed) stored leaves."""
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("compress", [False, True])
def test_a_flipped_bit_is_refused_naming_the_file(tmp_path, compress):
    tree = {"w": jnp.linspace(-1.0, 1.0, 64)}
    path = save_checkpoint(tmp_path, 7, tree, {}, compress=compress)
    if compress:
        flip_a_bit_of_the_body(path)
    else:
        flip_exponent_bit(path, np.float32(1.0))  # the last weight becomes 0.5
    with pytest.raises(ckpt.CheckpointError, match=r"ckpt_000000007\.msgpack is damaged.*sha256"):
        restore_checkpoint(path, tree)


def test_truncated_file_is_refused(tmp_path):
    path = save_checkpoint(tmp_path, 7, {"w": jnp.ones(64)}, {})
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ckpt.CheckpointError, match=r"ckpt_000000007\.msgpack is damaged"):
        restore_checkpoint(path, {"w": jnp.ones(64)})


def test_a_checkpoint_renamed_into_place_is_refused(tmp_path):
    save_checkpoint(tmp_path, 10, {"w": jnp.ones(3)}, {}, keep=2)
    save_checkpoint(tmp_path, 20, {"w": jnp.zeros(3)}, {}, keep=2)
    # Same shapes: only the step inside the file tells them apart.
    os.replace(tmp_path / "ckpt_000000010.msgpack", tmp_path / "ckpt_000000020.msgpack")
    with pytest.raises(ckpt.CheckpointError, match="holds step 10, not the step 20"):
        restore_checkpoint(tmp_path / "ckpt_000000020.msgpack", {"w": jnp.ones(3)})


def test_a_msgpack_beside_another_saves_sidecar_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "a", 10, {"w": jnp.ones(3)}, {})
    other = save_checkpoint(tmp_path / "b", 10, {"w": jnp.zeros(3)}, {})
    os.replace(other, path)  # same name and step, the sidecar stays a's
    with pytest.raises(ckpt.CheckpointError, match="does not belong to its sidecar"):
        restore_checkpoint(path, {"w": jnp.ones(3)})
    path.with_suffix(".json").unlink()
    with pytest.raises(ckpt.CheckpointError, match=r"sidecar ckpt_000000010\.json is missing"):
        restore_checkpoint(path, {"w": jnp.ones(3)})


def test_format_1_checkpoints_still_load(tmp_path):
    tree = {"w": np.arange(3.0)}
    payload = {"format": 1, "step": 4, "typed_keys": {}, "state": tree}
    path = tmp_path / "ckpt_000000004.msgpack"
    path.write_bytes(serialization.msgpack_serialize(payload))
    np.testing.assert_array_equal(restore_checkpoint(path, {"w": np.zeros(3)})["w"], tree["w"])


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ({"w": jnp.zeros((3, 5)), "k": jax.random.key(0)}, r"leaf 'w'.*float32\[3, 4\].*\[3, 5\]"),
        (
            {"w": jnp.zeros((3, 4), jnp.bfloat16), "k": jax.random.key(0)},
            r"leaf 'w'.*float32.*bfloat16",
        ),
        ({"w": jnp.zeros((3, 4)), "k": jax.random.PRNGKey(0)}, r"leaf 'k'.*raw array.*typed"),
        ({"w": jnp.zeros((3, 4)), "k": jax.random.key(0, impl="rbg")}, r"leaf 'k'.*impl"),
        ({"w": jnp.zeros((3, 4))}, r"unexpected leaves in checkpoint \['k'\]"),
        (
            {"w": jnp.zeros((3, 4)), "k": jax.random.key(0), "b": jnp.zeros(2)},
            r"missing from checkpoint \['b'\]",
        ),
    ],
)
def test_mismatch_raises_naming_leaf(tmp_path, target, message):
    path = save_checkpoint(tmp_path, 0, {"w": jnp.ones((3, 4)), "k": jax.random.key(1)}, {})
    with pytest.raises(ValueError, match=message):
        restore_checkpoint(path, target)


def test_nested_mismatch_names_full_path(tmp_path):
    path = save_checkpoint(tmp_path, 0, make_carry(0), {})
    bad = make_carry(0)
    bad = bad.replace(buffer=bad.buffer._replace(obs=jnp.zeros((2, 6), jnp.float16)))
    with pytest.raises(ValueError, match="'buffer/obs'"):
        restore_checkpoint(path, bad)


def test_not_a_checkpoint(tmp_path):
    p = tmp_path / "ckpt_000000001.msgpack"
    p.write_bytes(serialization.msgpack_serialize({"x": np.ones(2)}))
    with pytest.raises(ckpt.CheckpointError, match="not an ignt_jax checkpoint"):
        restore_checkpoint(p, {"x": np.ones(2)})
