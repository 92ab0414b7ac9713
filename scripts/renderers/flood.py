"""The table of ``callwm bench comm --flood N`` runs: what a receiver pays per scheme when
a radio floods the channel with forged messages; one row per wire format and scheme."""

from __future__ import annotations

from scripts.renderers.format import fmt, source, table

SCHEMES = ("none", "hmac", "ed25519", "ecdsa-p256")


def comm_flood(data: dict) -> str:
    """Per run (h in every message, keyframes) and scheme: forged messages a step, how
    many links accepted them, the receive side's ms per step without and with the flood,
    per forged message, and the bytes of the receivers' tables after the run."""
    header = ["h wire", "scheme", "forged / step", "forged links accepted / step"]
    header += ["receive ms / step, no flood", "receive ms / step, flood"]
    header += ["ms / forged message", "tables kB, no flood", "tables kB, flood"]
    header += ["chains held"]
    rows = []
    for run in data["runs"]:
        res = run["result"]
        flood = res["flood"]
        for scheme in SCHEMES:
            f = flood[scheme]
            rows.append(
                [
                    res["h_wire"],
                    f"`{scheme}`",
                    flood["forged_per_step"],
                    fmt(f["forged_links_accepted_per_step"]),
                    fmt(f["unflooded_receive_ms_per_step"], 1),
                    fmt(f["receive_ms_per_step"], 1),
                    fmt(f["receive_ms_per_forged_message"], 3),
                    fmt(f["unflooded_table_bytes"] / 1e3, 1),
                    fmt(f["table_bytes"] / 1e3, 1),
                    f["chains"],
                ]
            )
    return table(header, rows) + source(data)
