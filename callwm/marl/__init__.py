"""The ego-centric multi-agent loop: training, evaluation and metrics."""
