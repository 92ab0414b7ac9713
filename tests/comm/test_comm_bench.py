import argparse

import pytest

from callwm.bench import comm


def _args(scene="highway", time_decoder=True, **kw):
    kw["scene"] = scene
    parser = argparse.ArgumentParser()
    comm.add_arguments(parser)
    flags = [f"--{k}" for k, v in kw.items() if v == ""]  # store_true options
    argv = [x for k, v in kw.items() if v != "" for x in (f"--{k.replace('_', '-')}", str(v))]
    argv += flags
    return parser.parse_args(argv + (["--time-decoder"] if time_decoder else []))


def bench(scene="highway", **kw):
    return comm.run(_args(scene, time_decoder=False, **kw))


def test_bench_counts_bytes_per_setting_from_encoded_messages():
    out = bench(vehicles=40, agents=4, steps=3, model_size="XS", range=25)
    for setting in ("local", "lss", "lsi", "full"):
        assert {"bytes_by_field", "message_bytes", "mb_per_step"} <= set(out[setting])
    assert out["local"]["mb_per_step"] == 0
    lss, lsi, full = out["lss"], out["lsi"], out["full"]
    assert lss["bytes_by_field"]["h"] == 2 * 256 and lss["bytes_by_field"]["z"] == 20
    assert lss["bytes_by_field"]["waypoints"] == 1  # states only: an empty waypoint list
    assert lsi["bytes_by_field"]["waypoints"] > 1
    for s in (lss, lsi, full):
        assert abs(sum(s["bytes_by_field"].values()) - s["message_bytes"]) < 1e-6
        assert abs(s["mb_per_step"] - s["message_bytes"] * s["messages_per_step"] / 1e6) < 1e-9
    assert lss["messages_per_step"] == lsi["messages_per_step"] < 40
    assert full["messages_per_step"] == 40
    assert full["message_bytes"] > 20 * lsi["message_bytes"]
    assert out["fuse_ms_per_step"] > 0
    assert out["agents_present"] == 4  # the synthetic road has all agents from the start
    assert out["decodes_per_agent_step"] == out["lsi"]["links_fused_per_step"] / 4
    assert "decode_ms_per_message" not in out
    # local_wp: the same messages as lsi, without z and h
    wp = out["local_wp"]
    assert wp["bytes_by_field"]["z"] == wp["bytes_by_field"]["h"] == 0
    assert wp["messages_per_step"] == lsi["messages_per_step"]
    assert wp["message_bytes"] == lsi["message_bytes"] - 20 - 2 * 256
    assert out["full_nowp"] == full  # the same raw BEVs on the air


def test_wider_range_and_h_precision_change_bandwidth():
    narrow = bench(vehicles=40, agents=4, steps=2, model_size="XS", range=10)
    wide = bench(vehicles=40, agents=4, steps=2, model_size="XS", range=40)
    assert narrow["lsi"]["mb_per_step"] < wide["lsi"]["mb_per_step"]
    f32 = bench(vehicles=40, agents=4, steps=2, model_size="XS", range=10, h_dtype="float32")
    assert f32["lsi"]["bytes_by_field"]["h"] == 4 * 256


def test_decoder_timing_adds_the_receivers_own_decodes():
    out = bench(vehicles=20, agents=2, steps=2, model_size="XS", range=25, bev_size=64, image=32)
    timed = comm.run(
        _args(vehicles=20, agents=2, steps=2, model_size="XS", range=25, bev_size=64, image=32)
    )
    assert out["lsi"]["mb_per_step"] == timed["lsi"]["mb_per_step"]
    assert timed["decode_ms_per_message"] > 0
    extra = timed["receiver_ms_per_agent_step"] - timed["fuse_ms_per_agent_step"]
    assert abs(extra - timed["decodes_per_agent_step"] * timed["decode_ms_per_message"]) < 1e-9


@pytest.mark.parametrize("scene", ["highway", "sumo"])
def test_penetration_rate_limits_senders(scene):
    all_ = bench(scene=scene, vehicles=40, agents=4, steps=3, model_size="XS", range=60)
    half = bench(
        scene=scene, vehicles=40, agents=4, steps=3, model_size="XS", range=60, connected_rate=0.3
    )
    assert half["lsi"]["messages_per_step"] < 0.7 * all_["lsi"]["messages_per_step"]
    assert half["full"]["messages_per_step"] < 0.7 * all_["full"]["messages_per_step"]


def test_bench_on_sumo_traffic():
    out = bench(scene="sumo", vehicles=30, agents=3, steps=3, model_size="XS", range=40)
    assert 0 < out["vehicles_present"] <= 30
    assert out["full"]["messages_per_step"] == out["vehicles_present"]
    assert 0 < out["lsi"]["messages_per_step"] <= out["vehicles_present"]
    assert out["lsi"]["bytes_by_field"]["z"] == 20


def test_bad_arguments_are_one_line_errors(capsys):
    from callwm.cli import main

    assert main(["bench", "comm", "--vehicles", "5", "--agents", "9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--agents" in err[0]
    assert main(["bench", "comm", "--flood", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--flood" in err[0]


@pytest.mark.parametrize("drop", [0.0, 0.5])
def test_quality_with_perfect_decoding_matches_the_oracle(drop):
    out = bench(vehicles=60, agents=4, steps=3, model_size="XS", range=30, quality="", drop=drop)
    q = out["lsi_perfect_decoding"]
    assert q["oracle_shared_px_per_step"] > 100
    assert q["shared_precision"] > 0.9
    assert q["shared_recall"] > (0.9 if drop == 0 else 0.5)


def test_bench_counts_signature_bytes_and_verification_per_scheme():
    out = bench(vehicles=20, agents=2, steps=2, model_size="XS", range=25, auth="hmac")
    assert out["lsi"]["bytes_by_field"]["tag"] == 16
    signed = bench(vehicles=20, agents=2, steps=2, model_size="XS", range=25, auth="ed25519")
    assert signed["lsi"]["bytes_by_field"]["tag"] == 64
    assert signed["lsi"]["message_bytes"] == out["lsi"]["message_bytes"] + 48
    costs = signed["auth_costs"]
    assert {k: v["tag_bytes"] for k, v in costs.items()} == {
        "hmac": 16,
        "ed25519": 64,
        "ecdsa-p256": 64,
    }
    per_agent = signed["lsi"]["links_accepted_per_step"] / 2
    for c in costs.values():
        assert c["sign_ms_per_message"] > 0 and c["verify_ms_per_message"] > 0
        assert abs(c["verify_ms_per_agent_step"] - c["verify_ms_per_message"] * per_agent) < 1e-9


def test_keyframe_wire_beside_todays_with_the_same_keys():
    kw = dict(vehicles=40, agents=4, steps=6, model_size="XS", range=25)
    full, key = bench(**kw), bench(**kw, h_wire="keyframe", keyframe_every=3)
    assert set(key["lsi"]) == set(full["lsi"]) and set(key["lss"]) == set(full["lss"])
    k = key["keyframes"]
    assert k["full_mb_per_step"] == full["lsi"]["mb_per_step"]
    assert key["lsi"]["mb_per_step"] < full["lsi"]["mb_per_step"] / 2
    assert k["keyframes_per_step"] + k["deltas_per_step"] == key["lsi"]["messages_per_step"]
    assert (
        abs(k["keyframe_mb_per_step"] + k["delta_mb_per_step"] - key["lsi"]["mb_per_step"]) < 1e-9
    )
    assert (
        key["lsi"]["bytes_by_field"]["action"] > 0 and "action" not in full["lsi"]["bytes_by_field"]
    )
    assert k["decodable_share"] == 1.0 and k["rssm_steps_per_agent_step"] > 0
    assert k["h_max_abs_error_vs_sender"] <= 5e-4  # about the float16 keyframe's rounding
    lossy = bench(**kw, h_wire="keyframe", keyframe_every=3, drop=0.3)["keyframes"]
    assert 0.0 < lossy["decodable_share"] < 0.9
    # deltas that repeat two steps: 43 bytes more, and links get over lost deltas
    deep = bench(**kw, h_wire="keyframe", keyframe_every=3, drop=0.3, delta_history=3)
    assert deep["keyframes"]["delta_bytes"] == lossy["delta_bytes"] + 1 + 2 * 21
    assert deep["keyframes"]["decodable_share"] > lossy["decodable_share"]


def test_a_flood_is_refused_under_every_signing_scheme_and_bounded_under_none():
    out = bench(vehicles=30, agents=3, steps=3, model_size="XS", range=25, flood=20)
    flood = out["flood"]
    assert flood["forged_per_step"] == 20
    for scheme in ("hmac", "ed25519", "ecdsa-p256"):
        f = flood[scheme]
        assert f["forged_links_accepted_per_step"] == 0
        assert f["refused"]["tag"] >= 3 * 20  # each forged message checked once, refused
        assert f["table_bytes"] == f["unflooded_table_bytes"]  # the flood holds nothing
        assert f["cached_keys"] <= 30
    none = flood["none"]
    assert none["forged_links_accepted_per_step"] >= 20  # no tag: accepted by some agent
    assert none["table_bytes"] > none["unflooded_table_bytes"]
    assert none["receive_ms_per_step"] > 0
