"""docs/extending.md's example of a subscriber runs as written: it sees a training run's
env steps from the first."""

import re

from extending_examples import run_example


def test_a_subscriber_of_the_rollout_counts_a_training_runs_near_misses():
    last = run_example("A subscriber")
    found = re.fullmatch(r"(\d+) of (\d+) agent-steps under 2 s to collision, (\d+) crashes", last)
    assert found, last
    near, steps, _ = map(int, found.groups())
    # smoke: 2 agent slots, 40 env steps, at least one agent acting in each
    assert 40 <= steps <= 80 and near <= steps
