import torch

from callwm.dreamer.dists import (
    TwoHot,
    categorical_kl,
    free_bits,
    sample_onehot,
    symexp,
    symlog,
    unimix_logits,
)


def test_symexp_inverts_symlog():
    x = torch.tensor([-1e4, -37.5, -1.0, -1e-3, 0.0, 1e-3, 0.5, 2.0, 1e4], dtype=torch.float64)
    torch.testing.assert_close(symexp(symlog(x)), x)
    assert symlog(torch.tensor(1e4)) < 10  # it compresses large magnitudes


def test_twohot_round_trip_and_weights():
    th = TwoHot(255)
    x = torch.tensor([-300.0, -2.5, 0.0, 0.7, 13.0, 1000.0])
    code = th.encode(x)
    assert code.shape == (6, 255)
    torch.testing.assert_close(code.sum(-1), torch.ones(6))
    assert ((code > 0).sum(-1) <= 2).all()  # at most two neighbouring bins
    torch.testing.assert_close(th.decode(code), x, rtol=1e-4, atol=1e-4)


def test_twohot_log_prob_is_highest_at_the_encoded_value():
    th = TwoHot(255)
    logits = torch.log(th.encode(torch.tensor([4.0])).clamp_min(1e-8))  # (1, 255)
    targets = torch.tensor([-4.0, 0.0, 3.0, 4.0, 5.0])
    lp = th.log_prob(logits.expand(5, -1), targets)
    assert lp.argmax() == 3
    torch.testing.assert_close(th.mean(logits)[0], torch.tensor(4.0), rtol=1e-3, atol=1e-3)


def test_free_bits_clamps_the_summed_kl_and_stops_its_gradient():
    # 32 latents of 32 classes; p slightly off q on every latent: summed KL < 1 nat
    q = torch.zeros(1, 32, 32)
    p_small = torch.zeros(1, 32, 32)
    p_small[..., 0] = 0.1
    p_big = torch.zeros(1, 32, 32)
    p_big[..., 0] = 3.0
    for logits, below in ((p_small, True), (p_big, False)):
        logits = logits.clone().requires_grad_()
        kl = categorical_kl(torch.log_softmax(logits, -1), torch.log_softmax(q, -1))
        per_latent = categorical_kl(
            torch.log_softmax(logits[:, :1], -1), torch.log_softmax(q[:, :1], -1)
        )
        torch.testing.assert_close(kl, 32 * per_latent)  # summed over the latents
        loss = free_bits(kl, 1.0)
        loss.sum().backward()
        if below:
            assert kl.item() < 1.0 and loss.item() == 1.0
            assert logits.grad.abs().max() == 0
        else:
            assert kl.item() > 1.0 and loss.item() == kl.item()
            assert logits.grad.abs().max() > 0


def test_unimix_floors_every_class_probability():
    logits = torch.tensor([[50.0, -50.0, -50.0, -50.0]])
    p = unimix_logits(logits, 0.01).exp()
    torch.testing.assert_close(p.sum(-1), torch.ones(1))
    assert p.min() >= 0.01 / 4 - 1e-7
    assert p[0, 0] > 0.99


def test_straight_through_sample_is_one_hot_with_probability_gradient():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2000, 4, requires_grad=True)
    logp = torch.log_softmax(logits, -1)
    s = sample_onehot(logp, g)
    torch.testing.assert_close(s.detach().sum(-1), torch.ones(2000))
    torch.testing.assert_close(s.detach(), s.detach().round(), atol=1e-6, rtol=0)
    (s[:, 0]).sum().backward()
    assert logits.grad.abs().sum() > 0  # gradients pass straight through
    # frequencies follow the probabilities
    probs = torch.softmax(torch.tensor([2.0, 0.0, 0.0, -2.0]), -1)
    freq = sample_onehot(torch.log(probs).expand(20000, 4), g).mean(0)
    torch.testing.assert_close(freq, probs, atol=0.02, rtol=0)
