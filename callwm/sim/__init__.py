"""The SUMO traffic world: roads, vehicles, agents, rewards, the PettingZoo env and its
single-agent Gymnasium form."""


def __getattr__(name: str):
    # lazy, so that importing callwm.sim.world_state stays light
    if name == "make_env":
        from callwm.sim.env import make_env

        return make_env
    if name == "make_gym_env":  # registers the Gymnasium ids too (callwm.sim.gym_env)
        from callwm.sim.gym_env import make_gym_env

        return make_gym_env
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
