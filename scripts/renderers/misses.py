"""Tables of the policy studies under scripts/measure: what a trained policy misses
(``policy_misses``) and what its world model predicts of its route (``route_reward``)."""

from __future__ import annotations

from scripts.renderers.format import fmt, source, table


def policy_misses(data: dict) -> str:
    """Per ``scripts.measure.policy_misses`` run: success overall, by the lane changes on
    the route and by how the episode ended (episodes in brackets), and each collision."""
    ends = {"offroad": "off-road", "None": "time limit or still driving"}

    def cells(groups: dict, names: dict) -> str:
        return "<br>".join(
            f"{names.get(k, k)}: {fmt(g['success_rate'], 1)} ({g['episodes']})"
            for k, g in groups.items()
        )

    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [
                f"`{r['command']}`",
                "- (idle action)" if res.get("policy") == "idle" else res["updates"],
                f"{fmt(res['success_rate'], 1)} ({res['episodes']})",
                cells(res["by_lane_changes"], {}),
                cells(res["by_end"], ends),
                "<br>".join(map(_collision, res.get("collisions", []))) or "-",
            ]
        )
    header = ["run", "updates", "success % (episodes)", "by lane changes on the route"]
    header += ["by how the episode ended", "each collision: what was hit, where, speeds"]
    return table(header, rows) + source(data)


def _collision(c: dict) -> str:
    """One agent's collision: what it hit, that vehicle's place in the agent's frame the
    step before (m ahead, m to the left), whether the agent's sensor saw it then (where
    the file says) and both speeds."""
    seen = {True: ", in view", False: ", out of view"}.get(c.get("seen"), "")
    return (
        f"{c['with']} at {c['ahead_m']:+g} / {c['left_m']:+g} m{seen}, "
        f"{c['speed']:g} and {c['other_speed']:g} m/s"
    )


def route_reward(data: dict) -> str:
    """Per ``scripts.measure.route_reward`` run and route-distance bin: the reward the
    world model predicts against the true one, and how well it decodes its route."""
    rows = []
    for r in data["runs"]:
        res = r["result"]
        for b in res["by_route_distance"]:
            lo, hi = b["metres"]
            rows.append(
                [
                    f"`model.route_weight={res['route_weight']:g}`, {res['updates']} updates",
                    f"{lo:g}-{hi:g} m" if hi is not None else f"> {lo:g} m",
                    b["steps"],
                    fmt(b["predicted_reward"], 2),
                    fmt(b["reward"], 2),
                    fmt(b["route_iou"], 2),
                ]
            )
    header = ["run", "from the route", "agent steps", "predicted reward", "reward"]
    header += ["route IoU"]
    return table(header, rows) + source(data)
