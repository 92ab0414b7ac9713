"""The SUMO traffic world: roads, vehicles, agents, rewards and the PettingZoo env."""
