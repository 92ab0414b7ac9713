"""The report's one-paragraph finding: LSI against local and against full, each claim a
difference paired by seed with its interval, and the policies that collapsed."""

from callwm.report.experiment import finding


def _episodes(success: int, n: int = 40) -> dict:
    """n episodes of 10 waypoints, ``success`` of every 10 episodes reaching all."""
    reached = [10 if i % 10 < success else 0 for i in range(n)]
    return {
        "reached": reached,
        "planned": [10] * n,
        "returns": [float(r) for r in reached],
        "steps": [50] * n,
        "collided": [r == 0 for r in reached],
    }


def _m(seed, success, iou5=0.2, bw=0.01, **kw):
    per = _episodes(success)
    return {
        "eval_seed": seed,
        "iou@5": iou5,
        "bandwidth_mb": bw,
        "success_rate": 10.0 * success,
        "avg_return": sum(per["returns"]) / len(per["returns"]),
        "per_episode": per,
        **kw,
    }


def test_finding_states_each_claim_as_a_paired_difference_with_its_interval():
    metrics = {
        "lsi": [_m(10001, 9, 0.30), _m(10000, 8, 0.25)],  # out of order: paired by seed
        "local": [_m(10000, 2, 0.20), _m(10001, 3, 0.32)],
        "full": [_m(10000, 8, 0.5, bw=0.1), _m(10001, 9, 0.5, bw=0.1)],
    }
    text = finding(metrics, [5])
    # success: seed 10000 80 - 20, seed 10001 90 - 30: +60 points, far from zero
    assert "LSI against Local obs.: success +60.0 [" in text
    claim = text.split("LSI against Local obs.: success ")[1].split(")")[0]
    low = float(claim.split("[")[1].split(",")[0])
    assert 30 < low < 60 and "(LSI ahead" in text.split("; return")[0]
    # IoU has no episode records: drawn over the two seeds' differences (+0.05, -0.02)
    assert "IoU at 5 steps +0.015 [-0.020, +0.050] (not resolved: the interval holds 0)" in text
    # against full: the same success in both seeds, so the interval is [0, 0]
    assert "LSI against Full obs.: success +0.0" in text
    assert "10 % of full sharing's 0.1000 MB" in text
    assert "Neither world model" not in text and "one action" not in text


def test_finding_flags_collapsed_policies_and_empty_predictions():
    still = {"collapsed": True, "action_share": 97.5, "action_entropy": 0.12}
    metrics = {"lsi": [_m(1, 5, 0.0, **still)], "local": [_m(1, 5, 0.0)]}
    text = finding(metrics, [5])
    assert "Neither world model predicts" in text
    assert (
        "one action, whatever it sees: LSI (CALL) (evaluation seed 1: one action in 97.5 %" in text
    )
    assert "one seed and no episode records: no interval" in text  # IoU with one seed
    assert finding({"lsi": [_m(1, 1)]}, [5]).startswith("LSI and local were not both run")


def test_finding_says_where_each_setting_beats_holding_its_last_frame():
    def floors(held, moved):
        return {"hold_iou@5": held, "hold_ego_iou@5": moved}

    metrics = {  # lsi beats the better floor in both seeds, local only in one
        "lsi": [_m(1, 5, 0.30, **floors(0.2, 0.25)), _m(2, 5, 0.32, **floors(0.2, 0.22))],
        "local": [_m(1, 5, 0.20, **floors(0.1, 0.25)), _m(2, 5, 0.30, **floors(0.2, 0.22))],
    }
    text = finding(metrics, [5])
    assert "IoU above the persistence baseline" in text
    assert "LSI (CALL) at 5;" in text and "Local obs. at no horizon" in text
    one = {s: ms[:1] for s, ms in metrics.items()}  # one seed ranks nothing
    assert "LSI (CALL) not resolved (one seed: no interval)" in finding(one, [5])
    assert "persistence" not in finding({s: [_m(1, 5)] for s in ("lsi", "local")}, [5])
