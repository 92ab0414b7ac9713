"""Tables of ``callwm bench comm --h-wire keyframe`` runs: bytes and decoding, the delta
history under loss, and resync requests; one row per run."""

from __future__ import annotations

from collections.abc import Callable

from scripts.renderers.format import fmt, source, table


def _keyframe_table(data: dict, header: list[str], cells: Callable, key=None) -> str:
    """One row per ``bench comm --h-wire keyframe`` run (sorted by ``key`` of its result,
    if given): its range and loss, then ``cells(result, result["keyframes"])``."""
    results = [r["result"] for r in data["runs"]]
    rows = [
        [f"{res['range_m']:g} m", f"{res['drop']:g}", *cells(res, res["keyframes"])]
        for res in (sorted(results, key=key) if key else results)
    ]
    return table(["range", "loss", *header], rows) + source(data)


def keyframes(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe`` run: bytes, decoding and drift."""
    header = ["h", "messages / step", "keyframes / step", "MB / step"]
    header += ["MB / step, h every step", "decodable links", "decoded px differ %"]
    header += ["max abs h error"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            res["h_dtype"],
            fmt(res["lsi"]["messages_per_step"]),
            fmt(k["keyframes_per_step"]),
            fmt(res["lsi"]["mb_per_step"], 4),
            fmt(k["full_mb_per_step"], 4),
            fmt(k["decodable_share"], 2),
            f"{100 * k.get('decoded_px_differ_share', float('nan')):.2f}",
            f"{k['h_max_abs_error_vs_sender']:.1e}",
        ],
    )


def keyframe_history(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe --delta-history K`` run, by range, loss and K:
    bytes per delta, per keyframe and per step, and the share of links that decode."""
    header = ["delta history K", "bytes / delta", "bytes / keyframe"]
    header += ["MB / step", "decodable links", "RSSM steps / agent step"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            k["delta_history"],
            fmt(k["delta_bytes"], 1),
            fmt(1e6 * k["keyframe_mb_per_step"] / k["keyframes_per_step"], 1),
            fmt(res["lsi"]["mb_per_step"], 4),
            fmt(k["decodable_share"], 2),
            fmt(k["rssm_steps_per_agent_step"], 1),
        ],
        key=lambda res: (res["range_m"], res["drop"]),
    )


def keyframe_resync(data: dict) -> str:
    """Per ``bench comm --h-wire keyframe --[no-]resync`` run, by range, loss, K and
    resync: keyframes and requests per step, their bytes, and the links that decode."""
    header = ["delta history K", "resync", "keyframes / step"]
    header += ["requests / step", "request bytes / step", "MB / step", "decodable links"]
    return _keyframe_table(
        data,
        header,
        lambda res, k: [
            k["delta_history"],
            "yes" if k["resync"] else "no",
            fmt(k["keyframes_per_step"]),
            fmt(k["requests_per_step"]),
            fmt(k["request_bytes_per_step"], 0),
            fmt(res["lsi"]["mb_per_step"], 4),
            fmt(k["decodable_share"], 2),
        ],
        key=lambda res: (
            res["range_m"],
            res["drop"],
            res["keyframes"]["delta_history"],
            res["keyframes"]["resync"],
        ),  # fmt: skip
    )
