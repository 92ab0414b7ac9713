"""Tables of ``callwm bench`` speed runs: one renderer per target, one row per command."""

from __future__ import annotations

import shlex

from scripts.renderers.format import fmt, source, table


def sim(data: dict) -> str:
    keys = ["env_steps_per_s", "agent_steps_per_s", "sumo_only_steps_per_s"]
    keys += ["sumo_read_poses_steps_per_s", "env_over_sumo_only", "collisions", "teleports"]
    header = ["command", *[f"`{k}`" for k in keys]]
    rows = [[f"`{r['command']}`", *[fmt(r["result"].get(k)) for k in keys]] for r in data["runs"]]
    return table(header, rows) + source(data)


def bev(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append([f"`{r['command']}`", fmt(res["bev_per_s"]), fmt(res["env_steps_per_s"])])
    return table(["command", "`bev_per_s`", "`env_steps_per_s`"], rows) + source(data)


def comm(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res, cmd = r["result"], shlex.split(r["command"])
        rng = cmd[cmd.index("--range") + 1] if "--range" in cmd else "30"
        rows.append(
            [
                "all" if rng == "inf" else f"{rng} m",
                fmt(res["lsi"]["messages_per_step"]),
                fmt(res["lsi"]["message_bytes"]),
                fmt(res["lsi"]["mb_per_step"], 3),
                fmt(res["lss"]["mb_per_step"], 3),
                f"{fmt(res['full']['mb_per_step'])} / {fmt(res['full_packed']['mb_per_step'])}",
                fmt(res["lsi"]["received_mb_per_agent_step"], 3),
                fmt(res["send_ms_per_step"]),
                fmt(res["fuse_ms_per_step"]),
            ]
        )
    header = ["range", "lsi messages / step", "lsi mean message B", "lsi MB / step"]
    header += ["lss MB / step", "full MB / step (raw / 1-bit)", "lsi MB received / agent"]
    header += ["send ms / step", "fuse ms / step"]
    return table(header, rows) + source(data)


def receiver(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        q = res.get("lsi_perfect_decoding", {})
        rows.append(
            [
                f"`{r['command']}`",
                fmt(res["lsi"]["links_fused_per_step"]),
                fmt(q.get("shared_recall"), 2),
                fmt(q.get("shared_precision"), 2),
                fmt(res.get("decode_ms_per_message")),
                fmt(res.get("receiver_ms_per_agent_step")),
            ]
        )
    header = ["command", "lsi links fused / step", "shared recall", "shared precision"]
    header += ["decode ms / message", "receiver ms / agent step"]
    return table(header, rows) + source(data)


def model(data: dict) -> str:
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [
                f"`{r['command']}`",
                res.get("precision", "?"),
                fmt(res["s_per_update"]),
                fmt(res["transitions_per_s"]),
                fmt(res["policy_step_ms"]),
            ]
        )
    header = ["command", "precision", "s per update", "transitions/s", "policy step ms"]
    return table(header, rows) + source(data)


def model_phases(data: dict) -> str:
    """Where an update's time and FLOPs go, per phase, and the update against the peak."""
    rows = []
    for r in data["runs"]:
        res = r["result"]
        label = f"{res['size']} {res['image']}px {res['batch']}×{res['length']} {res['precision']}"
        for name, ph in res["phases"].items():
            rows.append([label, name, fmt(ph["s"]), fmt(100 * ph["share"], 1), fmt(ph["gflop"]),
                         fmt(ph["gflops"])])  # fmt: skip
        rows.append([label, "**update**", fmt(res["s_per_update"]), "100",
                     fmt(res["gflop_per_update"]), f"{fmt(res['gflops'])} of {fmt(res['peak_gflops'])}"
                     f" peak ({fmt(100 * res['peak_share'], 0)} %)"])  # fmt: skip
    header = ["model", "phase", "s", "share %", "GFLOP", "GFLOP/s"]
    return table(header, rows) + source(data)


def params(data: dict) -> str:
    parts = ["world_model", "actor", "critic", "total"]
    rows = []
    for r in data["runs"]:
        res = r["result"]
        rows.append(
            [res["size"], res["image"], *[f"{res[f'params_{p}'] / 1e6:.1f}M" for p in parts]]
        )
    return table(["size", "image", *parts], rows) + source(data)


def train(data: dict) -> str:
    keys = ["env_steps_per_s", "agent_transitions_per_s", "updates_per_s", "worker_step_ms"]
    keys += ["update_ms", "learner_busy"]
    rows = []
    for r in data["runs"]:
        for w in r["result"]["runs"]:
            rows.append([w["workers"], *[fmt(w[k]) for k in keys]])
    return table(["workers", *[f"`{k}`" for k in keys]], rows) + source(data)


def learners(data: dict) -> str:
    """``callwm bench train --learners``: one row per command and learner count."""
    keys = ["updates_per_s", "transitions_per_s", "update_ms"]
    rows = []
    for r in data["runs"]:
        res = r["result"]
        for n in res["runs"]:
            scale = res["scaling"].get(str(n["learners"]), {}).get("updates_per_s", 1.0)
            rows.append(
                [res["size"], res["batch"], n["learners"], *[fmt(n[k]) for k in keys], fmt(scale)]
            )
    header = ["size", "batch", "learners", *[f"`{k}`" for k in keys], "x one learner"]
    return table(header, rows) + source(data)


def group_actors(data: dict) -> str:
    """``callwm bench train --group-actors``: the same run with the groups learning in
    the run's process and in one Ray actor each."""
    rows = []
    for r in data["runs"]:
        res = r["result"]
        groups = " + ".join(f"{g['agents']} {g['size']}" for g in res["groups"])
        for n in res["runs"]:
            where = "one actor per group" if n["group_actors"] else "the run's process"
            speed = res["speedup"] if n["group_actors"] else 1.0
            rows.append(
                [
                    groups,
                    where,
                    res["steps"],
                    n["updates"],
                    fmt(n["seconds"]),
                    fmt(n["updates_per_s"]),
                    fmt(speed),
                ]  # fmt: skip
            )
    header = ["groups", "learning in", "env steps", "updates", "seconds", "`updates_per_s`"]
    return table([*header, "x in process"], rows) + source(data)
