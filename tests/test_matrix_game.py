"""QTRAN's non-monotonic matrix game: what each critic can represent, and what each learner reaches.

Payoff [[8, -12, -12], [-12, 0, 0], [-12, 0, 0]]; the optimum is 8 at (0, 0).
"""

import numpy as np
import pytest

import envs
from experiments.reproduce.matrix_game import critic_fit_error, greedy_payoffs

PAYOFF = np.array(envs.make("games:matrix").payoff, dtype=np.float64)


def best_additive_fit_max_error(payoff: np.ndarray) -> float:
    """The least-squares additive fit ``a_i + b_j`` under uniform joint actions, exactly:
    row means + column means - grand mean; its max abs error over the joint actions."""
    fit = payoff.mean(1, keepdims=True) + payoff.mean(0, keepdims=True) - payoff.mean()
    return float(np.max(np.abs(fit - payoff)))


@pytest.mark.parametrize("algo", ["vdn_ignt", "qmix_ignt", "qtran_ignt", "fop_ignt"])
def test_ignt_critics_reproduce_the_payoff_matrix(algo):
    assert critic_fit_error(algo) <= 0.5


def test_additive_critic_cannot_reproduce_it():
    best = best_additive_fit_max_error(PAYOFF)
    assert best == pytest.approx(14.222, abs=1e-3)
    err = critic_fit_error("vdn_mac")  # VDN structure, identity transform: additive
    assert err >= best - 1.0  # stays near the best additive fit's error ...
    assert err > 10.0  # ... far from reproducing the matrix


def test_qtran_reaches_the_optimum():
    assert greedy_payoffs("qtran", seeds=4) == [8.0] * 4


@pytest.mark.parametrize("algo, max_hits", [("vdn", 0), ("qmix", 1)])
def test_monotonic_factorisations_miss_the_optimum(algo, max_hits):
    """Expected behaviour, the known IGM failure: with uniformly random joint actions VDN's and
    QMIX's greedy joint actions are not (0, 0). Measured: VDN 0 of 4 seeds at 8, QMIX 1 of 4."""
    payoffs = greedy_payoffs(algo, seeds=4)
    assert set(payoffs) <= {8.0, 0.0, -12.0}
    assert sum(p == 8.0 for p in payoffs) <= max_hits


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["vdn_ignt", "vdn_mac"])
def test_actor_critics_end_at_a_joint_action_of_the_matrix(algo):
    """Whether the IGNT actors reach 8 is measured and reported in the README, not asserted:
    this checks only that training ends at a deterministic joint action of the game."""
    payoffs = greedy_payoffs(algo, seeds=4)
    assert len(payoffs) == 4 and set(payoffs) <= set(PAYOFF.reshape(-1).tolist())
