import pytest
import torch

from callwm.config import ModelConfig
from callwm.dreamer.behavior import Behavior
from callwm.dreamer.nets import Decoder, Encoder
from callwm.dreamer.sizes import SIZES
from callwm.dreamer.trainer import Trainer
from callwm.dreamer.world_model import WorldModel
from callwm.errors import UserError

XS = SIZES["XS"]
C, A = 7, 15


def masks(*shape, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(shape, generator=g) < 0.3).to(torch.uint8) * 255


@pytest.mark.parametrize("image", [16, 32, 64, 128])
def test_encoder_decoder_shapes(image):
    enc = Encoder(C, image, 4)
    x = masks(2, C, image, image)
    e = enc(x)
    assert e.shape == (2, enc.out_dim) and enc.out_dim == 4 * (image // 8) * 16
    dec = Decoder(10, C, image, 4)
    assert dec(torch.randn(3, 10)).shape == (3, C, image, image)


def test_bad_image_size_is_a_user_error():
    with pytest.raises(UserError, match="power of two"):
        Encoder(C, 48, 4)


@pytest.fixture(scope="module")
def wm():
    torch.manual_seed(0)
    return WorldModel(XS, C, 32, A)


def test_world_model_sequence_shapes(wm):
    b, t = 3, 5
    obs = masks(b, t, C, 32, 32)
    act = torch.randint(0, A, (b, t))
    first = torch.zeros(b, t, dtype=torch.bool)
    post, post_lp, prior_lp = wm.rssm.observe(wm.embed(obs), wm.rssm.one_hot(act), first)
    assert post.h.shape == (b, t, XS.deter) and post.z.shape == (b, t, 32, 32)
    assert post_lp.shape == prior_lp.shape == (b, t, 32, 32)
    torch.testing.assert_close(post_lp.exp().sum(-1), torch.ones(b, t, 32))
    batch = {
        "image": obs,
        "action": act,
        "reward": torch.randn(b, t),
        "is_first": first,
        "is_terminal": first,
    }
    loss, post2, metrics = wm.loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert {"wm/image", "wm/reward", "wm/cont", "wm/kl"} <= set(metrics)


def test_step_decode_and_open_loop_shapes(wm):
    b = 4
    state = wm.initial(b)
    assert state.h.shape == (b, XS.deter) and state.z.shape == (b, 32, 32)
    obs = masks(b, C, 32, 32)
    new = wm.step(obs, state, torch.zeros(b, dtype=torch.long), torch.ones(b, dtype=torch.bool))
    assert new.z_indices.shape == (b, 32) and new.z_indices.dtype == torch.int64
    assert int(new.z_indices.max()) < 32
    with torch.no_grad():
        from_idx = wm.decode(new.z_indices, new.h)
        from_onehot = wm.decode(new.z, new.h)
    assert from_idx.shape == (b, C, 32, 32)
    torch.testing.assert_close(from_idx, from_onehot)
    out = wm.open_loop(
        masks(b, 3, C, 32, 32),
        torch.randint(0, A, (b, 3)),
        torch.zeros(b, 3, dtype=torch.bool),
        torch.randint(0, A, (b, 6)),
    )
    assert out["image"].shape == (b, 6, C, 32, 32)
    assert 0 <= float(out["image"].min()) and float(out["image"].max()) <= 1
    assert out["z"].shape == (b, 6, 32) and out["h"].shape == (b, 6, XS.deter)
    assert out["context_z"].shape == (b, 32) and out["context_h"].shape == (b, XS.deter)


def test_filtering_the_real_frames_shares_the_open_loop_path_up_to_its_first_step(wm):
    b, tc, k = 3, 4, 5
    obs = masks(b, tc + k, C, 32, 32, seed=1)
    act = torch.randint(0, A, (b, tc + k), generator=torch.Generator().manual_seed(2))
    first = torch.zeros(b, tc + k, dtype=torch.bool)
    first[:, 0] = True
    out = wm.open_loop(obs[:, :tc], act[:, :tc], first[:, :tc], act[:, tc:])
    real = wm.filter_frames(obs, act, first)
    assert real["z"].shape == (b, tc + k, 32) and real["one_step"].shape == (b, tc + k, C, 32, 32)
    assert torch.equal(real["z"][:, tc - 1], out["context_z"])  # the same context filtered
    # one step ahead of the context, the two predict the same frame the same way
    torch.testing.assert_close(real["one_step"][:, tc], out["image"][:, 0])
    # later, one-step predictions see the real frames the open loop does not
    assert not torch.allclose(real["one_step"][:, -1], out["image"][:, -1])


def test_is_first_resets_to_the_learned_initial_state(wm):
    state = wm.initial(2)
    other = type(state)(torch.randn(2, XS.deter), state.z.roll(1, -1))
    a = torch.tensor([3, 3])
    reset, act = wm.rssm.reset(other, wm.rssm.one_hot(a), torch.tensor([True, False]))
    torch.testing.assert_close(reset.h[0], state.h[0])
    torch.testing.assert_close(reset.h[1], other.h[1])
    assert act[0].sum() == 0 and act[1].sum() == 1


def test_zero_initialised_reward_and_critic_outputs(wm):
    beh = Behavior(wm, units=XS.units, layers=XS.layers)
    for head in (wm.reward, beh.critic):
        assert head.out.weight.abs().sum() == 0 and head.out.bias.abs().sum() == 0
    feat = torch.randn(5, wm.rssm.feat_dim)
    torch.testing.assert_close(wm.twohot.mean(wm.reward(feat)), torch.zeros(5))


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_policy_step_and_trainer_update_shapes(precision):
    tr = Trainer(
        ModelConfig(size="XS", image=16, horizon=3, precision=precision), channels=C, actions=A
    )
    assert tr.precision == precision
    n = 10
    obs = masks(n, C, 16, 16)
    action, state = tr.policy_step(obs, None, torch.zeros(n, dtype=torch.long), torch.ones(n))
    assert action.shape == (n,) and int(action.max()) < A and int(action.min()) >= 0
    assert state.h.shape == (n, XS.deter) and state.z_indices.shape == (n, 32)
    assert state.h.dtype == torch.float32
    mode, _ = tr.policy_step(obs, state, action, torch.zeros(n), sample=False)
    assert mode.shape == (n,)
    b, t = 2, 4
    batch = {
        "image": masks(b, t, C, 16, 16).numpy(),
        "action": torch.randint(0, A, (b, t)).numpy(),
        "reward": torch.randn(b, t).numpy(),
        "is_first": torch.zeros(b, t, dtype=torch.bool).numpy(),
        "is_terminal": torch.zeros(b, t, dtype=torch.bool).numpy(),
    }
    before = [p.detach().clone() for p in tr.behavior.actor.parameters()]
    metrics = tr.update(batch)
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    after = list(tr.behavior.actor.parameters())
    assert any(not torch.equal(x, y) for x, y in zip(before, after, strict=True))
    assert tr.updates == 1


def test_actor_critic_loss_reaches_only_actor_and_critic(wm):
    beh = Behavior(wm, units=XS.units, layers=XS.layers, cfg=ModelConfig(horizon=4))
    wm.zero_grad(set_to_none=True)
    start = wm.initial(6)
    actor_loss, critic_loss, _ = beh.loss(wm, start, torch.ones(6))
    (actor_loss + critic_loss).backward()
    assert all(p.grad is None for p in wm.parameters())  # the world model is frozen
    assert all(p.grad is None for p in beh.slow_critic.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in beh.actor.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in beh.critic.parameters())
