"""The report's one-paragraph finding on LSI against local."""

from callwm.report.experiment import finding


def _m(seed, iou5, bw=0.01, ret=-10.0):
    return {"eval_seed": seed, "iou@5": iou5, "bandwidth_mb": bw, "avg_return": ret}


def test_finding_pairs_runs_by_seed_and_counts_wins():
    metrics = {
        "lsi": [_m(10001, 0.30, ret=-5.0), _m(10000, 0.25, ret=-7.0)],  # out of order
        "local": [_m(10000, 0.20, ret=-9.0), _m(10001, 0.32, ret=-8.0)],
        "full": [_m(10000, 0.5, bw=2.0)],
    }
    text = finding(metrics, [5])
    # means 0.275 vs 0.260; seed 10000 +0.050, seed 10001 -0.020
    assert "LSI 0.275 vs local 0.260 (LSI better, +0.015" in text
    assert "LSI ahead in 1 of 2 seeds: +0.050, -0.020" in text
    assert "against 2.0000 MB with full sharing" in text
    assert "Neither world model" not in text
    # returns -6.0 vs -8.5: seed 10000 +2.0, seed 10001 +3.0
    assert (
        "Average return: LSI -6.000 vs local -8.500 (LSI better, +2.500; LSI ahead in 2 of 2"
        in text
    )


def test_finding_says_when_no_model_predicts_vehicles():
    text = finding({"lsi": [_m(1, 0.0)], "local": [_m(1, 0.0)]}, [5])
    assert "LSI level with local, +0.000" in text and "Neither world model predicts" in text
    # a gain that rounds to +0.000 at the precision shown gets no verdict either way
    tiny = finding({"lsi": [_m(1, 0.1002)], "local": [_m(1, 0.1)]}, [5])
    assert "(LSI level with local, +0.000; LSI ahead in 1 of 1" in tiny
    worse = finding({"lsi": [_m(1, 0.09)], "local": [_m(1, 0.1)]}, [5])
    assert "(LSI not better, -0.010;" in worse
    assert finding({"lsi": [_m(1, 0.1)]}, [5]).startswith("LSI and local were not both run")
