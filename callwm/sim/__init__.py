"""The SUMO traffic world: roads, vehicles, agents, rewards and the PettingZoo env."""


def __getattr__(name: str):
    # lazy, so that importing callwm.sim.world_state stays light
    if name == "make_env":
        from callwm.sim.env import make_env

        return make_env
    raise AttributeError(name)
