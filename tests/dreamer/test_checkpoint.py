import numpy as np
import pytest
import torch

from callwm.config import ModelConfig
from callwm.dreamer import checkpoint
from callwm.dreamer.trainer import Trainer
from callwm.errors import UserError

C, A = 3, 4


def batch(seed):
    rng = np.random.default_rng(seed)
    return {
        "image": (rng.random((2, 5, C, 16, 16)) < 0.3).astype(np.uint8) * 255,
        "action": rng.integers(0, A, (2, 5)),
        "reward": rng.normal(size=(2, 5)).astype(np.float32),
        "is_first": rng.random((2, 5)) < 0.2,
        "is_terminal": rng.random((2, 5)) < 0.1,
    }


def make():
    return Trainer(ModelConfig(size="XS", image=16, horizon=4), channels=C, actions=A, seed=1)


def flat(trainer):
    return torch.cat([p.detach().flatten() for p in trainer.wm.parameters()]
                     + [p.detach().flatten() for p in trainer.behavior.parameters()]
                     + [b.flatten() for b in trainer.behavior.buffers()])  # fmt: skip


def test_resume_is_bit_for_bit(tmp_path):
    a = make()
    for i in range(2):
        a.update(batch(i))
    path = a.save(tmp_path / "ckpt.pt")
    b = Trainer(ModelConfig(size="XS", image=16, horizon=4), channels=C, actions=A, seed=99)
    b.load(path)
    assert b.updates == 2
    for opt_a, opt_b in ((a.wm_opt, b.wm_opt), (a.actor_opt, b.actor_opt)):
        sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
        assert sa.keys() == sb.keys() and len(sa) > 0
        for k in sa:
            for name in ("exp_avg", "exp_avg_sq", "step"):
                assert torch.equal(sa[k][name], sb[k][name])
    assert torch.equal(flat(a), flat(b))
    a.update(batch(5))
    b.update(batch(5))
    assert torch.equal(flat(a), flat(b))  # same sampling, same steps: identical weights


def test_corrupt_and_mismatched_checkpoints_are_one_line_errors(tmp_path):
    t = make()
    path = t.save(tmp_path / "ckpt.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(UserError, match="corrupt") as err:
        t.load(bad)
    assert "\n" not in str(err.value)
    other = Trainer(ModelConfig(size="XS", image=32), channels=C, actions=A)
    with pytest.raises(UserError, match="image: file 16 vs config 32"):
        other.load(path)
    checkpoint.save(tmp_path / "old.pt", {"arch": t.arch})
    data = torch.load(tmp_path / "old.pt", weights_only=True)
    data["version"] = 0
    torch.save(data, tmp_path / "old.pt")
    with pytest.raises(UserError, match="format version 0"):
        t.load(tmp_path / "old.pt")
    with pytest.raises(UserError, match="not found"):
        t.load(tmp_path / "missing.pt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.pt", "ckpt.pt", "old.pt"]
