"""callwm render: agents' BEVs side by side over a top-down overview, as a GIF, an MP4 or a PNG.

Agents take the idle action (keep speed and heading) until a trained policy drives them.
"""

from __future__ import annotations

import argparse

from callwm.bev.animation import check_suffix, film, write_animation
from callwm.bev.observer import make_observer
from callwm.config import load_config
from callwm.errors import UserError
from callwm.log import get_logger
from callwm.options import config_arguments
from callwm.progress import track
from callwm.settings import ground_truth_settings
from callwm.sim.env import make_env

log = get_logger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    config_arguments(parser)
    parser.add_argument(
        "--map", help="a name from callwm maps list, or an .xodr file (overrides sim.map)"
    )
    parser.add_argument("--agents", type=int, help="number of agents (overrides sim.agents)")
    parser.add_argument("--steps", type=int, default=100, help="steps to render")
    parser.add_argument(
        "--setting",
        default="oracle",
        choices=ground_truth_settings(),  # the others need messages and a world model
        help="information setting (oracle)",
    )
    parser.add_argument(
        "--out", required=True, help="output file: .gif, .mp4, or .png (the last frame)"
    )


def run(args: argparse.Namespace) -> int:
    out = check_suffix(args.out)
    if args.steps <= 0:
        raise UserError(f"--steps must be positive, got {args.steps}")
    overrides = [*args.overrides, f"setting={args.setting}"]
    if args.map:
        overrides.append(f"sim.map={args.map}")
    if args.agents is not None:
        overrides.append(f"sim.agents={args.agents}")
    cfg = load_config(args.preset, args.config, overrides)
    observer = make_observer(cfg)
    env = make_env(cfg, observer=observer)
    try:
        env.reset(seed=cfg.seed)
        states = [env.world_state]
        for _ in track(range(args.steps), total=args.steps, description="simulating"):
            if not env.agents:  # the episode ended: start the next one
                env.reset()
            env.step({})
            states.append(env.world_state)
    finally:
        env.close()
    frames = film(observer, states)
    write_animation(out, frames, fps=1.0 / cfg.sim.dt)
    log.info("wrote %s: %d frames of %dx%d px", out, len(frames), *frames[0].shape[1::-1])
    return 0
