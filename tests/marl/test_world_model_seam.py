"""The world-model seam: docs/extending.md's example of another world model runs as written."""

import re

from extending_examples import run_example


def test_a_subclass_of_the_world_model_runs_in_the_multi_agent_loop():
    last = run_example("A world model")
    # the fused BEVs were decoded through the subclass, and the link carried messages
    assert re.fullmatch(r"[1-9]\d* latents decoded, [1-9]\d* bytes sent in the last step", last)
