"""The peer's program: JaxMARL's QMIX trained once, trace, XLA compile and run timed apart.

Run by JaxMARL's own interpreter (``peer_jaxmarl.py`` starts it; it imports nothing of this
project). It imports the baseline script from a JaxMARL checkout (nothing of it is copied
here), builds its config as Hydra would (``config/config.yaml`` merged with
``config/alg/ql_rnn_mpe.yaml``), and prints one JSON line:

    JAXMARL_PYTHON experiments/bench/jaxmarl_timer.py JAXMARL_CHECKOUT TOTAL_TIMESTEPS SEED
"""

import json
import resource
import sys
import time


def main(repo: str, total: int, seed: int) -> dict:
    import jax
    import yaml

    qdir = f"{repo}/baselines/QLearning"
    sys.path.insert(0, qdir)
    import qmix_rnn

    with open(f"{qdir}/config/config.yaml") as f:
        base = yaml.safe_load(f)
    with open(f"{qdir}/config/alg/ql_rnn_mpe.yaml") as f:
        alg = yaml.safe_load(f)
    config = base | alg | {"TOTAL_TIMESTEPS": total, "SEED": seed, "NUM_SEEDS": 1}
    config |= {"WANDB_MODE": "disabled", "SAVE_PATH": None}
    env, _ = qmix_rnn.env_from_config(dict(config))
    rngs = jax.random.split(jax.random.PRNGKey(seed), 1)
    t0 = time.perf_counter()
    lowered = jax.jit(jax.vmap(qmix_rnn.make_train(config, env))).lower(rngs)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    out = jax.block_until_ready(compiled(rngs))
    t3 = time.perf_counter()
    return {
        "trace_s": t1 - t0,
        "xla_compile_s": t2 - t1,
        "run_s": t3 - t2,
        "env_steps": int(out["runner_state"][0].timesteps[0]),
        "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


if __name__ == "__main__":
    # Run as a file, this folder is first on sys.path; its modules (envs.py, train.py) must
    # not shadow the peer's imports.
    del sys.path[0]
    repo, total, seed = sys.argv[1], int(float(sys.argv[2])), int(sys.argv[3])
    print(json.dumps(main(repo, total, seed)))
