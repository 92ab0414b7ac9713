"""The SUMO traffic world: roads, vehicles, agents, rewards and the PettingZoo env."""


def __getattr__(name: str):
    # lazy, so that importing callwm.sim.world_state stays light
    if name == "make_env":
        from callwm.sim.env import make_env

        return make_env
    if name == "make_vec_env":
        try:
            from callwm.sim.vec_env import make_vec_env
        except ModuleNotFoundError as exc:
            if exc.name != "stable_baselines3":
                raise
            from callwm.errors import UserError

            raise UserError(
                "callwm.sim.make_vec_env needs stable-baselines3; pip install 'callwm[rl]'"
            ) from None
        return make_vec_env
    raise AttributeError(name)
