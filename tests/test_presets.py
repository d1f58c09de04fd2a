"""Presets against the reference files, value by value.

Each row: (our field, the reference's key, its value as the file writes it, file:line). The
expected values are typed in from the files (oxwhirl/pymarl and liyheng/FOP at their last
commits), not read from ``ignt_jax.config``, so a preset that drifts from its file fails here.
"""

import pytest

from ignt_jax.config import PRESETS, Config, ConfigError, default_preset, preset

# PyMARL src/config/default.yaml
DEFAULT_YAML = [
    ("gamma", "gamma", 0.99, "default.yaml:30"),
    ("batch_size", "batch_size", 32, "default.yaml:31"),
    ("lr", "lr", 0.0005, "default.yaml:33"),
    ("rms_alpha", "optim_alpha", 0.99, "default.yaml:35"),
    ("rms_eps", "optim_eps", 0.00001, "default.yaml:36"),
    ("grad_clip", "grad_norm_clip", 10, "default.yaml:37"),
    ("hidden_dim", "rnn_hidden_dim", 64, "default.yaml:41"),
]
# PyMARL src/config/envs/sc2.yaml
SC2_YAML = [
    ("timeout_terminal", "continuing_episode", False, "sc2.yaml:4"),  # ours is its negation
    ("eval_episodes", "test_nepisode", 32, "sc2.yaml:35"),
    ("eval_interval", "test_interval", 10000, "sc2.yaml:36"),
    ("total_steps", "t_max", 2050000, "sc2.yaml:40"),
]
_EPS = [
    ("epsilon_start", "epsilon_start", 1.0, ":5"),
    ("epsilon_finish", "epsilon_finish", 0.05, ":6"),
    ("epsilon_anneal_steps", "epsilon_anneal_time", 50000, ":7"),
    ("buffer_size", "buffer_size", 5000, ":11"),
    ("target_update_interval", "target_update_interval", 200, ":14"),
]
ALG_YAML = {
    "qmix": [
        *_EPS,
        ("mixing_embed_dim", "mixing_embed_dim", 32, "qmix.yaml:21"),
        ("hypernet_embed", "hypernet_embed", 64, "qmix.yaml:23"),
    ],
    "vdn": _EPS,
    "qtran": [
        *_EPS,
        ("qtran_hidden", "mixing_embed_dim", 64, "qtran.yaml:21"),
        ("qtran_opt_coef", "opt_loss", 1, "qtran.yaml:24"),
        ("qtran_nopt_coef", "nopt_min_loss", 0.1, "qtran.yaml:25"),
    ],
    # liyheng/FOP src/config/algs/fop.yaml
    "fop": [
        ("epsilon_start", "epsilon_start", 1.0, "fop.yaml:3"),
        ("epsilon_finish", "epsilon_finish", 0.05, "fop.yaml:4"),
        ("epsilon_anneal_steps", "epsilon_anneal_time", 50000, "fop.yaml:5"),
        ("target_update_interval", "target_update_interval", 200, "fop.yaml:11"),
        ("actor_lr", "lr", 0.0005, "fop.yaml:13"),
        ("lr", "c_lr", 0.0005, "fop.yaml:14"),
        ("td_lambda", "td_lambda", 0.8, "fop.yaml:17"),
        ("buffer_size", "buffer_size", 5000, "fop.yaml:21"),
        ("mixing_embed_dim", "mixing_embed_dim", 32, "fop.yaml:23"),
        ("fop_heads", "n_head", 4, "fop.yaml:24"),
        ("burn_in_episodes", "burn_in_period", 100, "fop.yaml:25"),
    ],
}


def _expected(field, value):
    return (not value) if field == "timeout_terminal" else value


@pytest.mark.parametrize("algo", ["vdn", "qmix", "qtran", "fop"])
def test_pymarl_preset_is_the_reference_yaml_composition(algo):
    config = preset("pymarl", algo=algo, env="smac:8m")
    for field, key, value, where in DEFAULT_YAML + SC2_YAML + ALG_YAML[algo]:
        assert getattr(config, field) == _expected(field, value), (field, key, where)


def test_pymarl_one_gradient_step_per_episode():
    """PyMARL's episode runner (src/run.py lines 169-179): one learner.train per collected
    episode, the target refreshed every 200 episodes, i.e. every 200 gradient steps."""
    c = preset("pymarl", algo="qmix")
    assert c.updates_per_iteration / c.n_envs == 1.0
    assert c.target_update_interval * c.updates_per_iteration / c.n_envs == 200
    p = preset("pymarl-parallel", algo="qmix")  # batch_size_run 8: one step per 8 episodes
    assert (p.n_envs, p.updates_per_iteration) == (8, 1)
    assert p.target_update_interval * p.updates_per_iteration / p.n_envs == 25


def test_fop_temperature_is_the_releases_schedule():
    """alpha = max(0.05, 0.5 - t/2e5) (FOP release fop_learner.py:54), also for IGNT-MAC."""
    import jax.numpy as jnp

    from ignt_jax.nn.schedules import linear_schedule

    for algo in ("fop", "qmix_ignt", "vdn_mac"):
        c = preset("pymarl", algo=algo)
        for t in (0, 3e4, 8.9e4, 9e4, 1.5e5, 1e6):
            ours = float(
                linear_schedule(c.alpha_start, c.alpha_finish, c.alpha_anneal_steps, jnp.float32(t))
            )
            assert ours == pytest.approx(max(0.05, 0.5 - t / 2e5), abs=1e-6), (algo, t)


def test_the_smac_presets_train_ignt_mac_actors_with_the_papers_eq16():
    """The paper's actors follow Eq. 16 (one joint sample, the score function); the exact
    expectation stays one override away, and the other presets keep Config's default."""
    for name in ("pymarl", "pymarl-parallel"):
        for algo in ("vdn_ignt", "qmix_mac", "fop_ignt"):
            assert preset(name, algo=algo).actor_estimator == "sample"
        assert preset(name, algo="vdn_ignt", actor_estimator="exact").actor_estimator == "exact"
    assert preset("mpe", algo="vdn_ignt").actor_estimator == Config().actor_estimator == "exact"


def test_presets_validate_override_and_name_their_errors():
    assert preset("mpe", algo="qmix", lr=3e-4).lr == 3e-4  # overrides win
    assert preset("matrix", algo="qtran").env == "games:matrix"
    for name in PRESETS:
        assert isinstance(preset(name, algo="vdn_ignt"), Config)
    with pytest.raises(ConfigError, match="unknown preset 'pymar'"):
        preset("pymar")
    with pytest.raises(ConfigError, match="batch_size"):
        preset("pymarl", algo="qmix", batch_size=0)


def test_default_preset_by_env():
    assert default_preset("smac:8m") == "pymarl"
    assert default_preset("mpe:cooperative_navigation") == "mpe"
    assert default_preset("games:matrix") == "matrix"
    assert default_preset("games:differential") == "differential"
