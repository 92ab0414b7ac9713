"""The paper's K-step error (Algorithm 1) on a scripted sequence, computed by hand."""

import numpy as np

from callwm.comm.error import paper_error


def test_paper_error_counts_every_step_of_the_window_and_the_weighted_route():
    # one agent, K = 2 steps, 2 latents of 2 classes, a 2 x 2 ego-route channel
    z_pred = np.array([[[[1.0, 0.0], [0.5, 0.5]], [[0.0, 1.0], [1.0, 0.0]]]])
    z_true = np.array([[[0, 0], [1, 1]]])
    # step 1: latent 2 is soft, (0.5 - 1)^2 + 0.5^2 = 0.5; step 2: latent 2 is wrong, 2
    route_pred = np.array([[[[1.0, 0.0], [0.0, 0.0]], [[0.5, 0.0], [0.0, 0.0]]]])
    route_true = np.array([[[[1.0, 0.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, 0.0]]]])
    # step 1: exact; step 2: 0.5^2 + 1^2 = 1.25, the route moved one pixel right
    e = paper_error(z_pred, z_true, route_pred, route_true, weight=2.0)
    assert np.allclose(e, [np.sqrt(0.5 + 2.0 + 2.0 * 1.25)])
    assert np.allclose(paper_error(z_pred, z_true, route_pred, route_true, 0.0), [np.sqrt(2.5)])


def test_an_exact_prediction_has_no_error_and_agents_are_scored_apart():
    z_true = np.array([[[1]], [[0]]])  # two agents, K = 1, one latent of 2 classes
    z_pred = np.eye(2)[np.array([[[1]], [[1]]])]  # agent 0 exact, agent 1 wrong
    route = np.ones((2, 1, 3, 3))
    e = paper_error(z_pred, z_true, route, route, weight=1.0)
    assert np.allclose(e, [0.0, np.sqrt(2.0)])
