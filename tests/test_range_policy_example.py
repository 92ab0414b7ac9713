"""docs/extending.md's range-policy example runs as written: the new policy decides the
ranges the rollout's agents listen at."""

from extending_examples import run_example


def test_a_new_range_policy_widens_the_agents_ranges_in_the_loop():
    # smoke: range_init 5 m, range_step 5 m, a decision every 5 steps, two agent slots
    assert run_example("A range policy") == "ranges [15.0, 15.0]"
