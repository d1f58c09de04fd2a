"""Seed sweeps across devices: the seed axis sharded over 2 (forced) host devices."""

import os
import subprocess
import sys
from pathlib import Path

from ignt_jax.training.sweep import process_seeds

SCRIPT = r"""
import jax, numpy as np
assert len(jax.devices()) == 2, jax.devices()
from ignt_jax.config import Config
from ignt_jax.training.loop import make_train, seed_keys, vmap_seeds
from ignt_jax.training.sweep import seed_sharding, shard_seeds
config = Config(algo="vdn", env="mpe:simple_spread", env_params={"N": 2}, seeds=2, n_envs=2,
                batch_size=4, buffer_size=16, eval_interval=100, eval_episodes=2, hidden_dim=16,
                length_buckets=2)  # the seeds share a batch length: a max across devices
init, step, plan = make_train(config)
def run(sharding):
    carry = shard_seeds(jax.jit(vmap_seeds(init))(seed_keys(config)), sharding)
    fn = jax.jit(vmap_seeds(step))
    for _ in range(2):
        carry, metrics = fn(carry)
    return carry, jax.device_get(metrics)
sharding = seed_sharding(2)
assert sharding is not None
carry, sharded = run(sharding)
assert len(carry.t_env.sharding.device_set) == 2, carry.t_env.sharding
_, single = run(None)
for name in sharded:
    np.testing.assert_allclose(sharded[name], single[name], rtol=1e-5, err_msg=name)
print("OK")
"""


def test_seed_axis_sharded_over_two_devices_matches_one_device():
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        PYTHONPATH=str(Path(__file__).resolve().parents[1]),
    )
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, timeout=600, capture_output=True, text=True
    )
    assert done.returncode == 0 and "OK" in done.stdout, done.stderr[-3000:]


def test_process_seed_blocks_are_disjoint():
    blocks = [process_seeds(10, 3, p) for p in range(3)]
    assert blocks == [[10, 11, 12], [13, 14, 15], [16, 17, 18]]


def test_two_processes_on_localhost_train_disjoint_seed_blocks(tmp_path):
    """``jax.distributed`` over two local processes: each trains its own block of seeds."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    common = [
        sys.executable,
        "-m",
        "ignt_jax.train",
        "--algo",
        "vdn",
        "--env",
        "mpe:simple_spread",
        "--env-params",
        '{"N": 2}',
        "--seeds",
        "2",
        "--n-envs",
        "2",
        "--batch-size",
        "4",
        "--buffer-size",
        "16",
        "--eval-interval",
        "50",
        "--total-steps",
        "50",
        "--eval-episodes",
        "2",
        "--hidden-dim",
        "8",
        "--quiet",
        "--out",
        str(tmp_path),
        "--coordinator",
        f"127.0.0.1:{port}",
        "--num-processes",
        "2",
    ]
    procs = [
        subprocess.Popen([*common, "--process-id", str(k)], env=env, stderr=subprocess.PIPE)
        for k in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err.decode()[-3000:]
    seeds = []
    for k in range(2):
        lines = (tmp_path / f"process_{k}" / "metrics.csv").read_text().splitlines()
        header = lines[0].split(",")
        seeds += [int(line.split(",")[header.index("seed")]) for line in lines[1:]]
    assert sorted(seeds) == [0, 0, 1, 1, 2, 2, 3, 3]  # each seed: step 0, then its one chunk


def test_importing_the_library_leaves_jax_uninitialised():
    """``jax.distributed.initialize`` must come before the backend starts: no module may start
    it at import (an MPE module once did, with a module-level ``jnp.array``)."""
    code = (
        "import jax._src.xla_bridge as xb\n"
        "import ignt_jax, ignt_jax.train, ignt_jax.episode_gif, envs.mpe, envs.smac, envs.games\n"
        "assert not xb.backends_are_initialized(), 'a module started the JAX backend'\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=300)
