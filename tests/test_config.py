"""The typed, frozen, validated config and the CLI's parsing of it."""

import dataclasses
import json

import pytest

from ignt_jax.cli import build_parser, config_from_args
from ignt_jax.config import ALGOS, Config, ConfigError


def test_defaults_are_pymarls():
    c = Config()
    assert (c.gamma, c.batch_size, c.buffer_size, c.target_update_interval) == (0.99, 32, 5000, 200)
    assert (c.epsilon_start, c.epsilon_finish, c.epsilon_anneal_steps) == (1.0, 0.05, 50_000)
    assert (c.grad_clip, c.lr, c.optimizer) == (10.0, 5e-4, "rmsprop")


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Config().gamma = 0.5


@pytest.mark.parametrize(
    "field, value, phrase",
    [
        ("algo", "dqn", "one of vdn"),
        ("gamma", 1.5, "in [0, 1]"),
        ("batch_size", 0, ">= 1"),
        ("optimizer", "sgd", "'rmsprop' or 'adam'"),
        ("transform", "flow", "'ignt' or 'identity'"),
        ("seeds", 2.5, "of type int"),
        ("lr", float("nan"), "finite"),
        ("batch_size", 64, "<= buffer_size"),
        ("length_buckets", 0, ">= 1"),
        ("learning_starts", -1, ">= 0"),
        ("execute", "joint", "'decentralised' (each agent's own action) or 'transformed'"),
    ],
)
def test_bad_values_name_the_field(field, value, phrase):
    kwargs = {field: value}
    if field == "batch_size" and value == 64:
        kwargs["buffer_size"] = 32
    with pytest.raises(ConfigError, match=field) as err:
        Config(**kwargs)
    assert phrase in str(err.value)


def test_more_length_buckets_than_episode_steps_is_an_error():
    from ignt_jax.training.loop import make_train

    with pytest.raises(ConfigError, match="length_buckets") as err:
        make_train(Config(algo="vdn", env="games:matrix", length_buckets=2))
    assert "episode limit" in str(err.value)


def test_unknown_field_lists_valid_ones():
    with pytest.raises(ConfigError, match=r"unknown config field.*learning_rate.*valid fields"):
        Config.from_dict({"learning_rate": 1e-3})


def test_algo_families_and_transforms():
    assert Config(algo="qmix").family == "value"
    assert Config(algo="fop").family == "fop"
    assert Config(algo="qtran_ignt").family == "mac" and Config(algo="qtran_ignt").mixer == "qtran"
    assert Config(algo="vdn_ignt").transform_kind == "ignt"
    assert Config(algo="vdn_mac").transform_kind == "identity"
    assert len(ALGOS) == 12


def test_cli_flags_and_config_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"algo": "qmix", "gamma": 0.9}))
    args = build_parser().parse_args(
        [
            "--config",
            str(path),
            "--gamma",
            "0.95",
            "--total-steps",
            "2e3",
            "--env-params",
            '{"N": 4}',
        ]
    )
    c = config_from_args(args)
    assert (c.algo, c.gamma, c.total_steps, c.env_params) == ("qmix", 0.95, 2000, {"N": 4})


def test_cli_rejects_bad_value(capsys):
    from ignt_jax.cli import main

    assert main(["--algo", "nope", "--out", "/tmp/never"]) == 2
    assert "algo" in capsys.readouterr().err


def test_json_roundtrip(tmp_path):
    c = Config(algo="fop_ignt", env_params={"N": 2})
    c.to_json(tmp_path / "c.json")
    assert Config.from_file(tmp_path / "c.json") == c
