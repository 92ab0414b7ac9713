"""DreamerV3 world model and actor-critic in PyTorch."""
