"""The reference implementations' formulas written in numpy, for tests to compare against."""

import numpy as np


def release_td_lambda(rewards, terminated, mask, target_qs, gamma, lam):
    """The recursion of ``build_td_lambda_targets`` (PyMARL's and the FOP release's
    ``src/utils/rl_utils.py`` lines 4-14), batch-major: ``target_qs [B, T+1, ...]`` holds
    ``Q(s_t)`` for every step, the others ``[B, T, ...]``; ``-> [B, T, ...]``."""
    ret = np.zeros_like(target_qs)
    ret[:, -1] = target_qs[:, -1] * (1 - np.sum(terminated, axis=1))
    for t in range(ret.shape[1] - 2, -1, -1):
        ret[:, t] = lam * gamma * ret[:, t + 1] + mask[:, t] * (
            rewards[:, t] + (1 - lam) * gamma * target_qs[:, t + 1] * (1 - terminated[:, t])
        )
    return ret[:, :-1]
