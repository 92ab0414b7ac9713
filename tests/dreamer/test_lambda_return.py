import torch

from callwm.dreamer.behavior import ReturnNorm, lambda_return


def test_lambda_return_matches_a_hand_computed_case():
    # H = 2, one trajectory; the second step ends the episode (cont 0)
    reward = torch.tensor([[1.0], [2.0]])  # r_0 (0->1), r_1 (1->2)
    value = torch.tensor([[10.0], [20.0], [30.0]])  # V_0, V_1, V_2
    disc = torch.tensor([[0.9], [0.0]])  # gamma * cont of states 1 and 2
    lam = 0.5
    # R_2 = V_2 = 30; R_1 = 2 + 0 * (...) = 2
    # R_0 = 1 + 0.9 * ((1 - 0.5) * V_1 + 0.5 * R_1) = 1 + 0.9 * (10 + 1) = 10.9
    ret = lambda_return(reward, value, disc, lam)
    torch.testing.assert_close(ret, torch.tensor([[10.9], [2.0]]))


def test_lambda_one_is_the_discounted_monte_carlo_return_bootstrapped_at_the_end():
    reward = torch.tensor([[1.0], [1.0], [1.0]])
    value = torch.tensor([[0.0], [0.0], [0.0], [8.0]])
    disc = torch.full((3, 1), 0.5)
    ret = lambda_return(reward, value, disc, 1.0)
    # R_2 = 1 + .5 * 8 = 5; R_1 = 1 + .5 * 5 = 3.5; R_0 = 1 + .5 * 3.5 = 2.75
    torch.testing.assert_close(ret[:, 0], torch.tensor([2.75, 3.5, 5.0]))


def test_return_norm_tracks_percentiles_with_a_floor():
    norm = ReturnNorm(decay=0.0, limit=1.0)  # decay 0: the stats are the last batch's
    ret = torch.linspace(0, 100, 10001)[:, None]
    scale = norm(ret)
    torch.testing.assert_close(scale, torch.tensor(90.0), rtol=1e-3, atol=1e-3)
    assert norm(torch.zeros(10, 3)) == 1.0  # a tiny spread is floored at the limit
    slow = ReturnNorm(decay=0.99, limit=1.0)
    slow(ret)
    torch.testing.assert_close(slow.high - slow.low, torch.tensor(0.9), rtol=1e-3, atol=1e-3)
