"""The paper's published numbers, as data, and what differs between them and ours.

Sources in the paper (ICLR 2025): Table 1 of the introduction (bandwidth; prediction
accuracy without sharing and with CALL at 5/30/60 steps) and the appendix's testing table
(success rate, average TTC, collision rate; full observation, LSI, LSS). Its experiments
run on CARLA Town04 with 250 vehicles; training takes 300k+ environment steps, and each
evaluation 15k steps. A setting the paper does not report is absent.
"""

from __future__ import annotations

# setting -> metrics.json key -> the paper's value, in the same unit as ours
PAPER: dict[str, dict[str, float]] = {
    "local": {"latent_accuracy@5": 75.0, "latent_accuracy@30": 63.0, "latent_accuracy@60": 58.0},
    "lsi": {
        "latent_accuracy@5": 87.0,
        "latent_accuracy@30": 80.0,
        "latent_accuracy@60": 72.0,
        "bandwidth_mb": 0.106,  # at 230 vehicles (its bandwidth figure; Table 1: 0.11 MB)
        "success_rate": 87.0,
        "avg_ttc": 2.845,
        "collision_rate": 0.28,
    },
    "full": {"bandwidth_mb": 5.0, "success_rate": 80.0, "avg_ttc": 2.233, "collision_rate": 0.59},
    "lss": {"success_rate": 52.0, "avg_ttc": 1.52, "collision_rate": 0.63},
}
PAPER_MAP, PAPER_VEHICLES, PAPER_EVAL_STEPS = "town04", 250, 15000


def paper_value(setting: str, key: str) -> float | None:
    return PAPER.get(setting, {}).get(key)


def paper_cell(setting: str, keys: tuple[str, ...]) -> str:
    """The paper's values of ``keys`` for ``setting``, joined by " / " ("-" where it has none)."""
    values = [paper_value(setting, k) for k in keys]
    if all(v is None for v in values):
        return "-"
    return " / ".join("-" if v is None else f"{v:g}" for v in values)


def budget_difference(meta: dict) -> str:
    """One sentence on how this experiment's budget and world differ from the paper's."""
    parts = []
    if meta["map"] != PAPER_MAP:
        parts.append(f"map `{meta['map']}` (the paper: CARLA Town04)")
    if meta["vehicles"] != PAPER_VEHICLES:
        parts.append(f"{meta['vehicles']} background vehicles (the paper: {PAPER_VEHICLES})")
    parts.append(f"{meta['steps']:,} training steps (the paper: 300k+)")
    if meta["eval_steps"] != PAPER_EVAL_STEPS:
        parts.append(f"{meta['eval_steps']:,} evaluation steps (the paper: 15k)")
    return "This experiment differs from the paper's in " + ", ".join(parts) + "."


TESTING_DIFFERENCE = (
    "Success rate is the paper's (waypoints reached / waypoints due); the paper does not say"
    " how its average TTC treats steps with nobody closing in, so set its TTC beside both of"
    " ours; its collision rate is ours (collision steps / all steps)."
)
ACCURACY_DIFFERENCE = (
    "The paper's 'prediction accuracy of the future latent state' is not defined further;"
    " ours is the share of the 32 latents whose open-loop prior mode equals the posterior"
    " mode, a strict reading. Its bandwidth is CALL's at 230 vehicles, sending h in float16"
    " every step; ours is the mean bytes actually sent per 0.1 s in this evaluation."
)
