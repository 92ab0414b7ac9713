"""docs/extending.md's example of an information setting runs as written."""

import re

from extending_examples import run_example


def test_a_setting_registered_in_a_script_runs_in_the_multi_agent_loop():
    last = run_example("An information setting")
    # its senders' raw BEVs were metered, their views shared, and no intention was drawn
    pattern = r"[1-9]\d* bytes sent, [1-9]\d* vehicles shared, intentions drawn in 0 steps"
    assert re.fullmatch(pattern, last)
