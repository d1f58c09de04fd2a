"""The continuous differential game: critic fits of the reward surface, and where actors end."""

import pytest

import envs
from experiments.differential_game import critic_r2, final_joint_actions


@pytest.mark.parametrize("algo", ["qtran_ignt", "qmix_ignt"])
def test_continuous_critics_fit_the_reward_surface(algo):
    # Measured: qtran_ignt 0.999, qmix_ignt 0.956.
    assert critic_r2(algo) >= 0.95


def test_vdn_structured_critic_with_ignt_beats_the_additive_one():
    """With d = 1 each IGNT bijection is a pure shift (scale exp(0) = 1), so the VDN-structured
    critic is f1(ũ1) + f2(ũ2) of a volume-preserving shear: measured R² 0.88-0.90 here, short
    of the 0.95 the richer mixers reach; the additive critic (identity transform) gets 0.42-0.46."""
    with_ignt, additive = critic_r2("vdn_ignt"), critic_r2("vdn_mac")
    assert with_ignt >= 0.85
    assert with_ignt > additive + 0.3


def test_vdn_ignt_actors_converge_to_an_optimum():
    """Which basin each seed ends in is reported in the README (measured: 4 of 4 local);
    this checks that each seed converges onto the top of the bump whose basin it is in."""
    env = envs.make("games:differential")
    for result in final_joint_actions("vdn_ignt", seeds=4):
        height = env.global_value if result["basin"] == "global" else env.local_value
        assert result["reward"] >= 0.9 * height, result
