"""Distribution of the one-step prediction error behind comm.c, per measure.

Drives the lsi setting of ``--preset`` (``quick``) on policy with exploration (as
training does) for ``--steps`` steps and records every live agent's error each step under three measures:
``kl`` (KL(posterior || prior), nats), ``latent`` (||prior - one-hot posterior mode||)
and ``latent_sampled`` (the same norm against the sampled z training acts on).
Window means are over ``comm.eval_every`` consecutive steps of one slot.

    python -m scripts.measure.errors [RUN_DIR] [--preset quick] [--steps 300] > out.json

Without RUN_DIR the model is untrained.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from callwm.comm.error import kl_error, latent_error
from callwm.config import load_config, load_run_config
from callwm.layout import RunDir
from callwm.marl.metering import prediction_errors
from callwm.marl.runtime import build_runtime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, nargs="?", help="a trained run (default: untrained)")
    parser.add_argument("--preset", default="quick", help="without a run: the preset (lsi)")
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    run = args.run
    cfg = load_run_config(run) if run else load_config(args.preset, overrides=["setting=lsi"])
    rt = build_runtime(cfg, seed=cfg.seed + 20_000)
    if run:
        rt.trainer.load(RunDir(run).model)
    rollout, wm = rt.rollout, rt.trainer.wm
    rows = {"kl": [], "latent": [], "latent_sampled": []}
    try:
        for _ in range(args.steps):
            rollout.step(explore=True)
            live = np.flatnonzero(rollout.live & ~rollout.is_first)
            if rollout.state is None or not len(live):
                continue
            st = rollout.state.index(live)
            with torch.inference_mode():
                obs = torch.as_tensor(rollout.obs[live])
                post = wm.posterior_logp(obs, st.h).float().numpy()
                prior = wm.prior_logp(st.h).float().numpy()
            none = np.zeros((len(live), 1, 2))
            off = np.zeros((len(live), 1), bool)
            sampled = st.z.float().argmax(-1).numpy()
            row = np.full((3, cfg.sim.agents), np.nan)
            row[0, live] = kl_error(post, prior)
            row[1, live] = latent_error(np.exp(prior), post.argmax(-1), none, none, off)
            row[2, live] = latent_error(np.exp(prior), sampled, none, none, off)
            assert np.allclose(row[0, live], prediction_errors(wm, st, rollout.obs[live], "kl"))
            for k, r in zip(rows, row, strict=True):
                rows[k].append(r)
    finally:
        rt.close()
    q = [5, 25, 50, 75, 95]
    out = {"model": str(run) if run else "untrained", "steps": args.steps, "measures": {}}
    w = cfg.comm.eval_every
    for k, v in rows.items():
        a = np.array(v)  # (T, A)
        n = (len(a) // w) * w
        win = np.nanmean(a[:n].reshape(-1, w, a.shape[1]), axis=1).ravel() if n else a[:0]
        out["measures"][k] = {
            "step_quantiles": dict(
                zip(map(str, q), np.nanpercentile(a, q).round(3).tolist(), strict=True)
            ),
            "step_mean": round(float(np.nanmean(a)), 3),
            "window_means": np.round(win[np.isfinite(win)], 3).tolist(),
        }
    json.dump(out, sys.stdout, indent=1)


if __name__ == "__main__":
    main()
