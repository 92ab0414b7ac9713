"""The range belongs to the learner: it survives episodes, checkpoints and resume, and the
oracle follows the same ranges as lsi; measurements of a trained run start from them."""

import json

import numpy as np
import pytest

from callwm.config import load_config
from callwm.marl.checkpoints import load_ranges
from callwm.marl.evaluate import evaluation_runtime
from callwm.marl.runtime import build_runtime
from callwm.marl.train import train
from callwm.sim.env import vehicle_id

# smoke: 20 prefill steps without errors, then a decision every 5 steps up to step 60
SMOKE = ["setting=lsi", "comm.policy=call", "comm.range_init=5", "comm.range_step=5"]


def smoke(tmp_path, *extra):
    return load_config("smoke", overrides=[*SMOKE, f"run_root={tmp_path}", *extra])


@pytest.mark.parametrize("c,expected", [(0.0, 20.0), (1e6, 5.0)])
def test_c_zero_reaches_range_max_and_a_huge_c_stays_at_range_init(tmp_path, c, expected):
    run = train(smoke(tmp_path, f"comm.c={c}", "comm.range_max=20"), out=tmp_path / "run")
    assert load_ranges(run)["ranges"] == [expected, expected]
    curves = [json.loads(line) for line in (run / "curves.jsonl").read_text().splitlines()]
    assert curves[-1]["comm/range_min"] == curves[-1]["comm/range_max"] == expected
    # measurements that drive the trained policy start where training ended, as evaluate
    _, rt = evaluation_runtime(run)
    try:
        assert list(rt.rollout.ranges.ranges()) == [expected, expected]
    finally:
        rt.close()


def test_resume_continues_from_the_checkpointed_ranges(tmp_path):
    run = train(smoke(tmp_path, "comm.c=0", "comm.range_max=100"), out=tmp_path / "run")
    # decisions with errors at steps 25, 30, ..., 60: eight widenings from 5 m
    assert load_ranges(run)["ranges"] == [45.0, 45.0]
    ckpt = run / "checkpoints" / "step-000000030"
    saved = json.loads((ckpt / "progress.json").read_text())["ranges"]
    assert saved["ranges"] == [15.0, 15.0] and saved["step"] == 30
    (run / "checkpoints" / "latest").write_text(ckpt.name + "\n")
    (run / "model.pt").unlink()
    (run / "ranges.json").unlink()
    train(None, resume=run)
    # six more widenings from the checkpoint's 15 m (a reset would end at 35 m)
    assert load_ranges(run)["ranges"] == [45.0, 45.0]


def test_oracle_follows_the_same_ranges_as_lsi(tmp_path):
    ranges = {}
    for setting in ("lsi", "oracle"):
        cfg = smoke(tmp_path, f"setting={setting}", "comm.c=0", "comm.range_max=40")
        rt = build_runtime(cfg, seed=3)
        rollout, seen, sent = rt.rollout, [], 0.0
        try:
            for _ in range(30):
                held = dict(rollout.slots.of)  # agents holding a slot during the step
                log = rollout.step(explore=False)
                seen.append(rollout.ranges.ranges())
                sent += log.sent_bytes
                state = rt.env.world_state
                ids = np.array([vehicle_id(n) for n in held], np.int64)
                if setting == "lsi":
                    heard = rt.env.observer.listening.of(ids)
                else:
                    row = {int(v): r for r, v in enumerate(state.ids)}
                    present = np.array([row[i] for i in ids if i in row], np.int64)
                    ids = state.ids[present]
                    heard = rt.env.observer.ranges(state, present)
                slot_of = {vehicle_id(n): s for n, s in held.items()}
                assert heard.tolist() == [seen[-1][slot_of[int(i)]] for i in ids]
        finally:
            rt.close()
        ranges[setting] = np.array(seen)
        assert sent > 0  # oracle: what its sharing would cost as raw-BEV messages
    assert np.array_equal(ranges["lsi"], ranges["oracle"])
    assert ranges["lsi"][-1].min() > 5.0  # they did adapt


def _decisions(run):
    return [json.loads(line) for line in (run / "range_decisions.jsonl").read_text().splitlines()]


def test_each_decision_records_every_slots_error_and_range(tmp_path):
    run = train(smoke(tmp_path, "comm.c=0", "comm.range_max=100"), out=tmp_path / "run")
    records = _decisions(run)
    assert [r["step"] for r in records] == list(range(5, 61, 5))  # every comm.eval_every
    for r in records:
        assert len(r["errors"]) == len(r["before"]) == len(r["after"]) == 2
        for err, before, after in zip(r["errors"], r["before"], r["after"], strict=True):
            assert after == (before + 5.0 if err is not None and err > 0 else before)
    assert all(e is None for e in records[0]["errors"])  # the prefill predicts nothing
    assert records[-1]["after"] == load_ranges(run)["ranges"]
    # a resume drops the decisions after its checkpoint and takes them again (on new
    # episodes, so with other errors)
    (run / "checkpoints" / "latest").write_text("step-000000030\n")
    (run / "model.pt").unlink()
    train(None, resume=run)
    again = _decisions(run)
    assert again[:6] == records[:6]
    assert [(r["step"], r["after"]) for r in again] == [(r["step"], r["after"]) for r in records]
