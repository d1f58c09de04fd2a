"""The continuous differential game: critic fits of the reward surface, and where actors end."""

import pytest

import envs
from experiments.reproduce.differential_game import critic_r2, final_joint_actions


def test_continuous_critic_fits_the_reward_surface():
    # Measured R²: qtran_ignt 0.9986 and 0.9993 (its joint network sees the whole transformed
    # action).
    assert critic_r2("qtran_ignt") >= 0.95


@pytest.mark.parametrize("algo", ["vdn_ignt", "qmix_ignt"])
def test_factorised_critics_with_ignt_beat_the_additive_one(algo):
    """With d = 1 each IGNT bijection is a pure shift (scale exp(0) = 1), so a VDN- or
    QMIX-structured critic is a (monotone) sum of utilities of a volume-preserving shear.
    Measured R² (seeds 0 and 1, one pass): vdn_ignt 0.84 and 0.91 (20k-step fits with 1-4
    passes: 0.82-0.93), qmix_ignt 0.92 and 0.99 (0.91-0.96 before QMIX's mixer took PyTorch's
    init); it moves with float rounding and seeds; the additive critic (vdn_mac, identity
    transform) gets 0.42-0.46."""
    r2 = critic_r2(algo)
    assert r2 >= 0.8
    assert r2 > critic_r2("vdn_mac") + 0.3


@pytest.mark.slow
def test_vdn_ignt_actors_converge_to_an_optimum():
    """Which basin each seed ends in is reported in the README (measured: 4 of 4 local);
    this checks that each seed converges onto the top of the bump whose basin it is in."""
    env = envs.make("games:differential")
    for result in final_joint_actions("vdn_ignt", seeds=4):
        height = env.global_value if result["basin"] == "global" else env.local_value
        assert result["reward"] >= 0.9 * height, result
